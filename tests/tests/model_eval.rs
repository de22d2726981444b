//! An independent second reading of the vehicle model, checked against `ramp model eval`.
//!
//! `reference` below is written straight from the paper (eq. 1, the Fiala forces of §II, eq. 3)
//! with the readings of DESIGN.md §1, in plain f64, without looking at `model/src`. The vehicle
//! constants are typed in from DESIGN.md §1 too, so the check also covers the built-in vehicle
//! file. The cases go through `ramp model eval`'s own stream function (JSON in, JSON out), so
//! parsing and printing at full precision are part of what is compared; `cli/tests/` checks
//! that the binary gives the same bytes.

use ramp::cmd::model::eval::{Summary, eval_stream};
use rand::rngs::StdRng;
use rand::{RngExt, SeedableRng};
use serde_json::{Value, json};

/// The model as the paper writes it, read as DESIGN.md §1 says.
mod reference {
    pub const M: f64 = 1970.0;
    pub const I_Z: f64 = 3900.0;
    pub const A: f64 = 1.35;
    pub const B: f64 = 1.52;
    pub const H_CG: f64 = 0.45;
    pub const R_W: f64 = 0.36;
    pub const I_W: f64 = 4.0;
    pub const C_LT: f64 = 15.0;
    pub const G: f64 = 9.81;

    /// Static axle loads `m g b/(a+b)`, `m g a/(a+b)`.
    pub fn nominal_loads() -> (f64, f64) {
        (M * G * B / (A + B), M * G * A / (A + B))
    }

    /// `θ = (μ_f, μ_r, C_f, C_r)`.
    #[derive(Clone, Copy, Debug)]
    pub struct Theta {
        pub mu_f: f64,
        pub mu_r: f64,
        pub c_f: f64,
        pub c_r: f64,
    }

    /// Which branch of the tire model a case took, to show the cases cover them all.
    #[derive(Clone, Copy, Debug, Default)]
    pub struct Regime {
        pub front_sliding: bool,
        pub front_locked: bool,
        pub rear_sliding: bool,
    }

    /// Fiala magnitude over slip, `F_total/σ`, with its limit `C` at `σ = 0`. The sliding
    /// threshold is in tan-space, `σ_slip = 3 F_max / C`.
    fn total_over_slip(sigma: f64, c: f64, f_max: f64) -> (f64, bool) {
        let sigma_slip = 3.0 * f_max / c;
        let sliding = sigma >= sigma_slip;
        if sigma == 0.0 {
            return (c, sliding);
        }
        let f_total = if sliding {
            f_max
        } else {
            c * sigma - c * c * sigma * sigma / (3.0 * f_max)
                + c * c * c * sigma * sigma * sigma / (27.0 * f_max * f_max)
        };
        (f_total / sigma, sliding)
    }

    /// `(F_xf, F_yf, F_xr, F_yr)` [N].
    pub fn forces(x: &[f64; 8], u: &[f64; 3], th: &Theta) -> ([f64; 4], Regime) {
        let [r, v, beta, omega_r, d_fz, ..] = *x;
        let [delta, _tau_comb_r, tau_brake_f] = *u;
        let (f_nom_zf, f_nom_zr) = nominal_loads();
        let f_zf = f_nom_zf - d_fz;
        let f_zr = f_nom_zr + d_fz;

        let tan_alpha_f = (v * beta.sin() + A * r) / (v * beta.cos()) - delta;
        let kappa_f = 0.0;
        let tan_alpha_r = (v * beta.sin() - B * r) / (v * beta.cos());
        let kappa_r = (R_W * omega_r - v) / v;

        // Front: brake force limited by the road, then the friction circle derates F_max.
        let brake_force = tau_brake_f / R_W;
        let f_xf = brake_force.max(-th.mu_f * f_zf);
        let front_locked = brake_force <= -th.mu_f * f_zf;
        let f_max_f = ((th.mu_f * f_zf).powi(2) - f_xf.powi(2)).sqrt();
        let sigma_f = (tan_alpha_f.powi(2) + kappa_f * kappa_f).sqrt();
        let (k_f, front_sliding) = total_over_slip(sigma_f, th.c_f, f_max_f);
        let f_yf = -k_f * tan_alpha_f;

        // Rear: coupled slip.
        let f_max_r = th.mu_r * f_zr;
        let sigma_r = (tan_alpha_r.powi(2) + kappa_r.powi(2)).sqrt();
        let (k_r, rear_sliding) = total_over_slip(sigma_r, th.c_r, f_max_r);
        let f_yr = -k_r * tan_alpha_r;
        let f_xr = k_r * kappa_r;

        let regime = Regime {
            front_sliding,
            front_locked,
            rear_sliding,
        };
        ([f_xf, f_yf, f_xr, f_yr], regime)
    }

    /// Paper eq. 1, with `Δφ̇ = β̇ + r − κ ṡ`; `τ_engine + τ_brakes,r = τ_comb,r`.
    pub fn time_derivative(x: &[f64; 8], u: &[f64; 3], th: &Theta, kappa: f64) -> [f64; 8] {
        let [r, v, beta, _omega_r, d_fz, e, dphi, _s] = *x;
        let [delta, tau_comb_r, _] = *u;
        let tau_engine = tau_comb_r.max(0.0);
        let tau_brake_r = tau_comb_r.min(0.0);
        let ([f_xf, f_yf, f_xr, f_yr], _) = forces(x, u, th);

        let r_dot = (A * f_yf * delta.cos() + A * f_xf * delta.sin() - B * f_yr) / I_Z;
        let v_dot = (-f_yf * (delta - beta).sin()
            + f_xf * (delta - beta).cos()
            + f_yr * beta.sin()
            + f_xr * beta.cos())
            / M;
        let beta_dot = -r
            + (f_yf * (delta - beta).cos() + f_xf * (delta - beta).sin() + f_yr * beta.cos()
                - f_xr * beta.sin())
                / (M * v);
        let omega_r_dot = (tau_engine + tau_brake_r - f_xr * R_W) / I_W;
        let d_fz_dot =
            -C_LT * (d_fz - H_CG / (A + B) * (f_xr + f_xf * delta.cos() - f_yf * delta.sin()));
        let e_dot = v * dphi.sin();
        let s_dot = v * dphi.cos() / (1.0 - kappa * e);
        let dphi_dot = beta_dot + r - kappa * s_dot;
        [
            r_dot,
            v_dot,
            beta_dot,
            omega_r_dot,
            d_fz_dot,
            e_dot,
            dphi_dot,
            s_dot,
        ]
    }

    /// Paper eq. 3: `x'(s) = (ṙ, v̇, β̇, ω̇_r, ΔḞ_z, ė, Δφ̇, 1) / ṡ`.
    pub fn path_derivative(x: &[f64; 8], u: &[f64; 3], th: &Theta, kappa: f64) -> [f64; 8] {
        let xt = time_derivative(x, u, th, kappa);
        let s_dot = xt[7];
        let mut xp = [0.0; 8];
        for i in 0..7 {
            xp[i] = xt[i] / s_dot;
        }
        xp[7] = 1.0 / s_dot;
        xp
    }
}

use reference::{Regime, Theta};

const DRY: Theta = Theta {
    mu_f: 1.02,
    mu_r: 1.08,
    c_f: 115e3,
    c_r: 280e3,
};
const WET: Theta = Theta {
    mu_f: 0.75,
    mu_r: 0.75,
    c_f: 95e3,
    c_r: 250e3,
};

struct Case {
    x: [f64; 8],
    u: [f64; 3],
    theta: Theta,
    kappa: f64,
}

/// A random case. The regimes are drawn on purpose: grip and sliding on each axle, front
/// braking up to lock (`τ_brakes,f = −3000 N m` locks once `μ_f F_zf < 8333 N`), rear wheelspin
/// and lock (`ω_r` far from `v / r_w`, down to 0), both scenarios' θ and curvature ±1/40.
fn random_case(rng: &mut StdRng) -> Case {
    let theta = match rng.random_range(0..4) {
        0 => DRY,
        1 => WET,
        2 => {
            // Table I, trajectory-analysis half.
            let t = [
                (0.70, 80e3, 240e3),
                (0.80, 140e3, 320e3),
                (0.85, 120e3, 280e3),
                (0.90, 140e3, 300e3),
                (1.05, 160e3, 320e3),
            ][rng.random_range(0..5)];
            Theta {
                mu_f: t.0,
                mu_r: t.0,
                c_f: t.1,
                c_r: t.2,
            }
        }
        _ => Theta {
            mu_f: rng.random_range(0.3..1.6),
            mu_r: rng.random_range(0.3..1.6),
            c_f: rng.random_range(50e3..350e3),
            c_r: rng.random_range(100e3..450e3),
        },
    };
    let v = rng.random_range(2.0..75.0);
    let grip = rng.random_bool(0.5);
    let (beta, r, delta) = if grip {
        let beta: f64 = rng.random_range(-0.05..0.05);
        let r = rng.random_range(-0.6..0.6);
        // Steer near the front axle's own slip so that it stays in grip.
        let delta =
            (v * beta.sin() + reference::A * r) / (v * beta.cos()) + rng.random_range(-0.08..0.08);
        (beta, r, delta)
    } else {
        (
            rng.random_range(-0.6..0.6),
            rng.random_range(-1.5..1.5),
            rng.random_range(-0.5..0.5),
        )
    };
    let free = v / reference::R_W;
    let omega_r = match rng.random_range(0..5) {
        0 => free * (1.0 + rng.random_range(-0.03..0.03)), // rolling, grip
        1 => free * (1.0 + rng.random_range(0.15..3.0)),   // wheelspin
        2 => free * rng.random_range(0.0..0.7),            // rear brake lock
        3 => 0.0,                                          // locked
        _ => rng.random_range(0.0..3.0 * free),
    };
    let tau_brake_f = match rng.random_range(0..4) {
        0 => 0.0,
        1 => -3000.0,
        _ => rng.random_range(-3000.0..0.0),
    };
    let tau_comb_r = if rng.random_bool(0.1) {
        0.0
    } else {
        rng.random_range(-4000.0..3500.0)
    };
    let kappa = match rng.random_range(0..4) {
        0 => 0.0,
        1 => 1.0 / 40.0,
        2 => -1.0 / 40.0,
        _ => rng.random_range(-1.0 / 40.0..1.0 / 40.0),
    };
    Case {
        x: [
            r,
            v,
            beta,
            omega_r,
            rng.random_range(-3000.0..3000.0),
            rng.random_range(-6.0..6.0),
            rng.random_range(-0.5..0.5),
            rng.random_range(0.0..601.33),
        ],
        u: [delta, tau_comb_r, tau_brake_f],
        theta,
        kappa,
    }
}

fn line_of(c: &Case) -> String {
    let t = &c.theta;
    json!({"x": c.x, "u": c.u, "theta": [t.mu_f, t.mu_r, t.c_f, t.c_r], "kappa": c.kappa})
        .to_string()
}

/// Run `ramp model eval`'s stream on `input` with the built-in vehicle.
fn eval(input: &str) -> (Summary, String, String) {
    let veh = model::VehicleConfig::builtin().chassis;
    let (mut out, mut err) = (Vec::new(), Vec::new());
    let summary = eval_stream(&veh, input.as_bytes(), &mut out, &mut err).unwrap();
    (
        summary,
        String::from_utf8(out).unwrap(),
        String::from_utf8(err).unwrap(),
    )
}

fn floats(v: &Value, key: &str, n: usize) -> Vec<f64> {
    let a: Vec<f64> = v[key]
        .as_array()
        .unwrap_or_else(|| panic!("`{key}` missing in {v}"))
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    assert_eq!(a.len(), n, "{key}");
    a
}

/// Absolute floor per output component: 1e-9 of the quantity's typical size, so that a value
/// that is 0 in exact arithmetic (a locked front's lateral force, a cancelling sum) compares
/// by its rounding noise, not by a relative error of 0/0.
const FORCE_SCALE: f64 = 1e4; // N
const X_SCALE: [f64; 8] = [1.0, 10.0, 1.0, 100.0, 1e4, 10.0, 1.0, 10.0];
const FLOOR: f64 = 1e-9;
const REL_TOL: f64 = 1e-9;

/// Running comparison of model values against reference values.
#[derive(Default)]
struct Comparison {
    /// Largest relative difference among values above their floor.
    max_rel: f64,
    /// Where it was.
    worst: String,
    /// Values outside `REL_TOL · |value| + FLOOR · scale`.
    failures: Vec<String>,
}

impl Comparison {
    fn check(&mut self, model: f64, reference: f64, scale: f64, what: impl Fn() -> String) {
        let diff = (model - reference).abs();
        let mag = model.abs().max(reference.abs());
        if diff > REL_TOL * mag + FLOOR * scale || !diff.is_finite() {
            self.failures.push(format!(
                "{}: model {model:e}, reference {reference:e}",
                what()
            ));
        }
        if mag > FLOOR * scale && diff / mag > self.max_rel {
            self.max_rel = diff / mag;
            self.worst = format!("{}: model {model:e}, reference {reference:e}", what());
        }
    }
}

#[test]
fn model_eval_agrees_with_an_independent_reading_of_the_paper() {
    let mut rng = StdRng::seed_from_u64(0x7a3b_2c91);
    let cases: Vec<Case> = (0..2000).map(|_| random_case(&mut rng)).collect();
    let input: String = cases.iter().map(|c| line_of(c) + "\n").collect();
    let (summary, out, err) = eval(&input);
    assert_eq!(err, "", "no case should be refused");
    assert_eq!(summary, Summary { good: 2000, bad: 0 });
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(lines.len(), cases.len());

    let mut cmp = Comparison::default();
    let mut counts = [0usize; 6];
    for (k, (case, line)) in cases.iter().zip(&lines).enumerate() {
        let got: Value = serde_json::from_str(line).unwrap();
        let (f_ref, regime): ([f64; 4], Regime) = reference::forces(&case.x, &case.u, &case.theta);
        let t_ref = reference::time_derivative(&case.x, &case.u, &case.theta, case.kappa);
        let s_ref = reference::path_derivative(&case.x, &case.u, &case.theta, case.kappa);
        counts[0] += usize::from(regime.front_sliding);
        counts[1] += usize::from(!regime.front_sliding);
        counts[2] += usize::from(regime.front_locked);
        counts[3] += usize::from(regime.rear_sliding);
        counts[4] += usize::from(!regime.rear_sliding);
        counts[5] += usize::from(case.x[3] == 0.0);

        let what =
            |name: &str, i: usize| format!("case {k} {name}[{i}] ({regime:?}) {}", line_of(case));
        for (i, (&a, &b)) in floats(&got, "forces", 4).iter().zip(&f_ref).enumerate() {
            cmp.check(a, b, FORCE_SCALE, || what("forces", i));
        }
        for (i, (&a, &b)) in floats(&got, "dxdt", 8).iter().zip(&t_ref).enumerate() {
            cmp.check(a, b, X_SCALE[i], || what("dxdt", i));
        }
        for (i, (&a, &b)) in floats(&got, "dxds", 8).iter().zip(&s_ref).enumerate() {
            // Path-progress rates are time rates over ṡ, with ṡ ≳ 1 m/s here.
            cmp.check(a, b, X_SCALE[i] / 10.0, || what("dxds", i));
        }
    }
    let (max_rel, worst, failures) = (cmp.max_rel, cmp.worst, cmp.failures);
    println!("max relative error {max_rel:e} at {worst}");
    println!(
        "regimes: front sliding {}, front grip {}, front locked {}, rear sliding {}, rear grip \
         {}, rear wheel stopped {}",
        counts[0], counts[1], counts[2], counts[3], counts[4], counts[5]
    );
    assert!(
        failures.is_empty(),
        "{} disagreements, first ones:\n{}",
        failures.len(),
        failures[..failures.len().min(10)].join("\n")
    );
    // The draw must have exercised every branch of the tire model.
    assert!(counts.iter().all(|&n| n >= 100), "regime counts {counts:?}");
}

#[test]
fn zero_slip_forces_are_finite_and_zero() {
    // Straight running at rolling wheelspeed: σ = 0 on both axles, where F_total/σ → C.
    // (r_w ω_r = 0.36 · 25 rounds to exactly 9, so κ_r is exactly 0.)
    let v = 9.0;
    let case = Case {
        x: [0.0, v, 0.0, 25.0, 0.0, 0.0, 0.0, 0.0],
        u: [0.0, 0.0, 0.0],
        theta: DRY,
        kappa: 0.0,
    };
    let (summary, out, err) = eval(&line_of(&case));
    assert_eq!((summary.good, err.as_str()), (1, ""));
    let got: Value = serde_json::from_str(out.trim()).unwrap();
    assert_eq!(floats(&got, "forces", 4), [0.0; 4]);
    assert_eq!(floats(&got, "dxdt", 8)[..7], [0.0; 7]);
    let dxds = floats(&got, "dxds", 8);
    assert_eq!(dxds[7], 1.0 / v);
}

#[test]
fn malformed_lines_are_reported_by_number_and_skipped() {
    let good = line_of(&Case {
        x: [0.1, 30.0, 0.02, 84.0, 100.0, 0.5, 0.01, 10.0],
        u: [0.05, 500.0, -200.0],
        theta: WET,
        kappa: 0.025,
    });
    let input = [
        good.clone(),                                        // 1
        "{not json".to_owned(),                              // 2
        String::new(),                                       // 3: blank, skipped
        good.replace("[0.05,500.0,-200.0]", "[0.05,500.0]"), // 4
        good.replace("0.75,0.75", "0.75,2.5"),               // 5
        good.replace("95000.0", "-1.0"),                     // 6
        "   ".to_owned(),                                    // 7: blank, skipped
        good.clone(),                                        // 8
    ]
    .join("\n");
    let (summary, out, err) = eval(&input);
    assert_eq!(summary, Summary { good: 2, bad: 4 }, "stderr:\n{err}");
    assert_eq!(out.lines().count(), 2);
    let msgs: Vec<&str> = err.lines().collect();
    assert_eq!(msgs.len(), 4, "{err}");
    assert!(msgs[0].starts_with("line 2: bad JSON"), "{err}");
    assert!(
        msgs[1].starts_with("line 4: `u` must have 3 values"),
        "{err}"
    );
    assert!(
        msgs[2].starts_with("line 5: `theta[1]` (mu_r) must be in (0, 2]"),
        "{err}"
    );
    assert!(
        msgs[3].starts_with("line 6: `theta[2]` (C_f) must be positive"),
        "{err}"
    );
    // The good lines before and after the bad ones give the same answer.
    let lines: Vec<&str> = out.lines().collect();
    assert_eq!(lines[0], lines[1]);
}
