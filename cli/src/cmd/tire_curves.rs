//! `ramp tire-curves`: the front lateral tire force `F_yf` over the slip angle `α` for several
//! tire parameter sets θ, at the static front load and without braking (paper Fig. 3).
//!
//! The sets are θ̄, the five trajectory-analysis samples of Table I and the wet-patch parameters
//! of the `wet` scenario. Writes `tire_curves.png` and `tire_curves.svg`.

use std::path::PathBuf;

use anyhow::Context;
use model::params::{TireParams, TireSets, Vehicle};
use model::tire;

use crate::cmd::args::{OutDirArg, VehicleArg};
use crate::plot::{LegendPosition, LineChart, RGBColor, Series};

/// Options of `ramp tire-curves`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub out: OutDirArg,
    #[command(flatten)]
    pub vehicle: VehicleArg,
    /// Tire-set TOML file (θ̄ and the Table I samples); default: the built-in
    /// config/tires.toml.
    #[arg(long, value_name = "FILE")]
    pub tires: Option<PathBuf>,
}

/// Half-width of the slip-angle range drawn [rad]: every set of Table I slides before it.
pub const ALPHA_MAX_RAD: f64 = 0.3;

/// Number of points per curve (odd, so that α = 0 is one of them).
pub const POINTS: usize = 241;

/// The plant's tire parameters on the wet patch of the `wet` scenario
/// (config/scenarios/wet.toml, DESIGN.md §2).
pub const WET: TireParams = TireParams::new(0.75, 0.75, 95e3, 250e3);

/// One curve: which θ, and `F_yf` [N] at each slip angle `α` [rad].
#[derive(Clone, Debug, PartialEq)]
pub struct TireCurve {
    /// Legend text, e.g. `θ¹: μ_f = 0.70, C_f = 80 kN`.
    pub label: String,
    /// The parameters the curve is drawn for.
    pub theta: TireParams,
    /// `(α [rad], F_yf [N])`, α increasing over `[−ALPHA_MAX_RAD, ALPHA_MAX_RAD]`.
    pub points: Vec<(f64, f64)>,
}

/// `F_yf` [N] of one front tire set at slip angle `alpha` [rad], load `fz` [N], no braking.
pub fn front_lateral_force(veh: &Vehicle, theta: &TireParams, fz: f64, alpha: f64) -> f64 {
    tire::front(alpha.tan(), fz, 0.0, veh.r_w, theta.mu_f, theta.c_f).fy
}

/// The curves drawn by the command: θ̄, the Table I analysis samples, the wet parameters,
/// each at the static front load `F_nom,zf`.
pub fn curves(veh: &Vehicle, sets: &TireSets) -> Vec<TireCurve> {
    const SUP: [&str; 10] = ["⁰", "¹", "²", "³", "⁴", "⁵", "⁶", "⁷", "⁸", "⁹"];
    let describe = |t: &TireParams| format!("μ_f = {:.2}, C_f = {} kN", t.mu_f, t.c_f / 1e3);
    // θ̄ = θ⁰ (Table I); a combining macron does not render in plotters' text, so θ⁰ it is.
    let mut named = vec![(
        format!("θ⁰ nominal: {}", describe(&sets.nominal)),
        sets.nominal,
    )];
    for (i, t) in sets.analysis.iter().enumerate() {
        let sup: String = (i + 1)
            .to_string()
            .bytes()
            .map(|d| SUP[usize::from(d - b'0')])
            .collect();
        named.push((format!("θ{sup}: {}", describe(t)), *t));
    }
    named.push((format!("wet patch: {}", describe(&WET)), WET));
    let fz = veh.f_nom_zf();
    named
        .into_iter()
        .map(|(label, theta)| {
            let points = (0..POINTS)
                .map(|k| {
                    let alpha = ALPHA_MAX_RAD * (2.0 * k as f64 / (POINTS - 1) as f64 - 1.0);
                    (alpha, front_lateral_force(veh, &theta, fz, alpha))
                })
                .collect();
            TireCurve {
                label,
                theta,
                points,
            }
        })
        .collect()
}

/// The chart of [`curves`], forces in kN.
pub fn chart(veh: &Vehicle, curves: &[TireCurve]) -> LineChart {
    let mut chart = LineChart::new(format!(
        "Front tire lateral force F_yf at the static front load F_zf = {:.0} N",
        veh.f_nom_zf()
    ))
    .x_axis("slip angle α", "rad")
    .y_axis("front lateral force F_yf", "kN")
    .x_range(-ALPHA_MAX_RAD, ALPHA_MAX_RAD)
    .legend(Some(LegendPosition::UpperRight));
    let last = curves.len().saturating_sub(1);
    for (i, c) in curves.iter().enumerate() {
        let s = Series::new(&c.label, c.points.iter().map(|&(a, f)| (a, f / 1e3)));
        chart.push(match i {
            0 => s.color(RGBColor(0, 0, 0)),
            i if i == last => s.dashed(),
            _ => s,
        });
    }
    chart
}

/// Run `ramp tire-curves`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let veh = args.vehicle.load()?.chassis;
    let sets = match &args.tires {
        Some(p) => TireSets::load(p).context("loading the tire sets (--tires)")?,
        None => TireSets::builtin(),
    };
    let dir = args.out.create()?;
    let saved = chart(&veh, &curves(&veh, &sets))
        .save(dir, "tire_curves")
        .context("tire-curves: writing the figure")?;
    println!("wrote {saved}");
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_and_count() {
        let veh = model::VehicleConfig::builtin().chassis;
        let c = curves(&veh, &TireSets::builtin());
        assert_eq!(c.len(), 7);
        assert!(c[0].label.starts_with("θ⁰ nominal"), "{}", c[0].label);
        assert_eq!(c[1].label, "θ¹: μ_f = 0.70, C_f = 80 kN");
        assert!(c[6].label.starts_with("wet"), "{}", c[6].label);
        assert!(c.iter().all(|c| c.points.len() == POINTS));
        assert_eq!(c[0].points[POINTS / 2], (0.0, 0.0));
    }
}
