//! `ramp tire-curves`: the files it writes, and the curves it draws.

use std::path::PathBuf;
use std::process::Command;

use ramp::cmd::tire_curves::{self, ALPHA_MAX_RAD, POINTS, WET};

#[test]
fn writes_a_png_and_an_svg() {
    let dir = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("tire_curves_cli/nested/out");
    let _ = std::fs::remove_dir_all(&dir);
    let out = Command::new(env!("CARGO_BIN_EXE_ramp"))
        .args(["tire-curves", "--out"])
        .arg(&dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("tire_curves.png"));

    let png = dir.join("tire_curves.png");
    let img = image::open(&png).expect("the PNG decodes");
    assert_eq!((img.width(), img.height()), ramp::plot::DEFAULT_SIZE);
    // Non-trivial: many distinct colors (the series), not a blank canvas.
    let rgb = img.to_rgb8();
    let mut colors: Vec<[u8; 3]> = rgb.pixels().map(|p| p.0).collect();
    colors.sort_unstable();
    colors.dedup();
    assert!(colors.len() > 50, "only {} colors", colors.len());

    let svg = std::fs::read_to_string(dir.join("tire_curves.svg")).unwrap();
    assert!(svg.contains("<svg") && svg.trim_end().ends_with("</svg>"));
    assert!(svg.contains("slip angle α [rad]") && svg.contains("wet patch"));
    assert!(
        svg.matches("<polyline").count() >= 7,
        "one line per θ at least"
    );
}

#[test]
fn bad_output_dir_is_an_error() {
    let file = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("tire_curves_cli_file");
    std::fs::write(&file, "not a directory").unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_ramp"))
        .args(["tire-curves", "--out"])
        .arg(&file)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("creating the output directory"), "{stderr}");
}

#[test]
fn curves_saturate_at_the_friction_limit() {
    let veh = model::VehicleConfig::builtin().chassis;
    let sets = model::TireSets::builtin();
    let curves = tire_curves::curves(&veh, &sets);
    assert_eq!(curves.len(), 1 + sets.analysis.len() + 1);
    assert_eq!(curves[0].theta, sets.nominal);
    assert_eq!(curves.last().unwrap().theta, WET);
    let fz = veh.f_nom_zf();
    for c in &curves {
        let limit = c.theta.mu_f * fz;
        let p = &c.points;
        assert_eq!(p.len(), POINTS);
        assert_eq!((p[0].0, p[POINTS - 1].0), (-ALPHA_MAX_RAD, ALPHA_MAX_RAD));
        // Fully sliding at both ends: |F_yf| = μ_f F_zf, pushing against the slip.
        for (end, sign) in [(p[0], 1.0), (p[POINTS - 1], -1.0)] {
            assert!(
                (end.1 - sign * limit).abs() <= 1e-9 * limit,
                "{}: {end:?}",
                c.label
            );
        }
        // Never beyond the limit, odd in α, and monotone (decreasing) in between.
        for w in p.windows(2) {
            assert!(
                w[1].1 <= w[0].1 + 1e-9,
                "{}: not monotone at {w:?}",
                c.label
            );
        }
        for k in 0..POINTS {
            assert!(p[k].1.abs() <= limit * (1.0 + 1e-12), "{}", c.label);
            assert!(
                (p[k].1 + p[POINTS - 1 - k].1).abs() <= 1e-9 * limit,
                "{}",
                c.label
            );
        }
        // Slope at the origin is the cornering stiffness: F_yf ≈ −C_f α.
        let (a, f) = p[POINTS / 2 + 1];
        assert!(
            (f / (-c.theta.c_f * a.tan()) - 1.0).abs() < 0.02,
            "{}",
            c.label
        );
    }
}
