//! The shared plot helpers write decodable PNGs and SVGs of the requested size.

use std::path::PathBuf;

use ramp::plot::{LegendPosition, LineChart, Series, save_panels};

#[test]
fn panels_stack_and_odd_data_is_drawn() {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("plot_api");
    std::fs::create_dir_all(&dir).unwrap();
    let s: Vec<f64> = (0..=300).map(|k| f64::from(k) * 2.0).collect();
    let speed = LineChart::new("Speed")
        .x_axis("path progress s", "m")
        .y_axis("speed v", "m/s")
        .series(Series::new(
            "nominal",
            s.iter().map(|&s| (s, 30.0 + 10.0 * (s / 100.0).sin())),
        ))
        .series(
            // A gap (NaN) splits the line instead of failing the chart.
            Series::new(
                "risk-averse",
                s.iter().map(|&s| {
                    (
                        s,
                        if s == 300.0 {
                            f64::NAN
                        } else {
                            29.0 + 9.0 * (s / 100.0).sin()
                        },
                    )
                }),
            )
            .dashed(),
        );
    let flat = LineChart::new("Sideslip")
        .x_axis("path progress s", "m")
        .y_axis("sideslip β", "rad")
        .legend(Some(LegendPosition::LowerLeft))
        .series(Series::new("constant", [(0.0, 0.0), (600.0, 0.0)]));
    let saved = save_panels(&dir, "panels", &[speed, flat], (900, 350)).unwrap();
    let img = image::open(&saved.png).unwrap();
    assert_eq!((img.width(), img.height()), (900, 700));
    let svg = std::fs::read_to_string(&saved.svg).unwrap();
    assert!(svg.contains("width=\"900\" height=\"700\""));
    assert!(svg.contains("sideslip β [rad]") && svg.contains("risk-averse"));
    assert!(save_panels(&dir, "none", &[], (900, 350)).is_err());
}
