//! `ramp model eval`: evaluate the vehicle model on JSON-lines cases.
//!
//! Each input line is one case,
//! `{"x":[r,v,beta,omega_r,dFz,e,dphi,s],"u":[delta,tau_comb_r,tau_brake_f],"theta":[mu_f,mu_r,C_f,C_r],"kappa":k}`,
//! and each answer one line,
//! `{"forces":[Fxf,Fyf,Fxr,Fyr],"dxdt":[…8],"dxds":[…8]}`: the tire forces
//! ([`model::vehicle::forces`]), the time derivative of `(r, v, β, ω_r, ΔF_z, e, Δφ, s)` (paper
//! eq. 1, [`model::vehicle::time_derivative`]) and the path-progress derivative of
//! `(r, v, β, ω_r, ΔF_z, e, Δφ, t)` (paper eq. 3, [`model::vehicle::path_derivative`]), all in SI
//! units and printed with full f64 precision (shortest round-trip form).
//!
//! A bad line gets a message on stderr naming its line number and the problem; evaluation goes
//! on with the next line, and the command fails at the end. Blank lines are skipped.

use std::io::{self, BufRead, BufReader, Read, Write};

use anyhow::{Context, bail};
use model::params::{TireParams, Vehicle};
use model::vehicle::{self, NU, NX};
use serde::{Deserialize, Serialize};

use crate::cmd::args::VehicleArg;

/// The long help of `ramp model eval` (set on its variant in `cmd/model/mod.rs`).
pub const LONG_ABOUT: &str = "Evaluate the vehicle model on JSON-lines cases read on stdin.\n\n\
Input, one case per line:\n  \
{\"x\":[r,v,beta,omega_r,dFz,e,dphi,s],\"u\":[delta,tau_comb_r,tau_brake_f],\
\"theta\":[mu_f,mu_r,C_f,C_r],\"kappa\":k}\n\
Output, one line per case:\n  \
{\"forces\":[Fxf,Fyf,Fxr,Fyr],\"dxdt\":[8 values],\"dxds\":[8 values]}\n\n\
dxdt is the time derivative of (r,v,beta,omega_r,dFz,e,dphi,s), dxds the path-progress \
derivative of (r,v,beta,omega_r,dFz,e,dphi,t). SI units: rad, m/s, rad/s, N, m, N m, 1/m. \
A malformed line is reported on stderr with its line number and skipped; the exit status is \
then non-zero. Blank lines are skipped.";

/// Options of `ramp model eval`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(flatten)]
    pub vehicle: VehicleArg,
}

/// Run `ramp model eval` on stdin and stdout.
pub fn run(args: Args) -> anyhow::Result<()> {
    let cfg = args.vehicle.load()?;
    let stdout = io::stdout().lock();
    let summary = eval_stream(
        &cfg.chassis,
        io::stdin().lock(),
        stdout,
        io::stderr().lock(),
    )
    .context("model eval: reading stdin or writing stdout")?;
    if summary.bad > 0 {
        bail!(
            "model eval: {} of {} cases were malformed (see the messages above)",
            summary.bad,
            summary.bad + summary.good
        );
    }
    Ok(())
}

/// One validated case.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Case {
    /// Time-domain state `(r, v, β, ω_r, ΔF_z, e, Δφ, s)`; `s` is not read by the model.
    pub x: [f64; NX],
    /// Controls `(δ, τ_comb,r, τ_brakes,f)`.
    pub u: [f64; NU],
    /// Tire parameters θ.
    pub theta: TireParams,
    /// Path curvature `κ` [1/m] at `s`.
    pub kappa: f64,
}

/// The answer to one case.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct Output {
    /// `(F_xf, F_yf, F_xr, F_yr)` [N], each axle in its wheel frame.
    pub forces: [f64; 4],
    /// Time derivative of `(r, v, β, ω_r, ΔF_z, e, Δφ, s)`.
    pub dxdt: [f64; NX],
    /// Path-progress derivative of `(r, v, β, ω_r, ΔF_z, e, Δφ, t)`.
    pub dxds: [f64; NX],
}

/// Counts of one run over an input stream.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Summary {
    /// Cases evaluated and written.
    pub good: usize,
    /// Non-blank lines rejected with a message.
    pub bad: usize,
}

/// The line as it comes: lengths and ranges are checked in [`parse_case`] so that the messages
/// can name the component.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawCase {
    x: Vec<f64>,
    u: Vec<f64>,
    theta: Vec<f64>,
    kappa: f64,
}

const X_NAMES: [&str; NX] = ["r", "v", "beta", "omega_r", "dFz", "e", "dphi", "s"];
const U_NAMES: [&str; NU] = ["delta", "tau_comb_r", "tau_brake_f"];
const THETA_NAMES: [&str; 4] = ["mu_f", "mu_r", "C_f", "C_r"];

/// `values` as an array of length `N` of finite numbers, or a message naming the bad component.
fn finite_array<const N: usize>(
    key: &str,
    names: &[&str; N],
    values: &[f64],
) -> Result<[f64; N], String> {
    let arr: [f64; N] = values.try_into().map_err(|_| {
        format!(
            "`{key}` must have {N} values ({}), got {}",
            names.join(", "),
            values.len()
        )
    })?;
    for (i, (v, name)) in arr.iter().zip(names).enumerate() {
        if !v.is_finite() {
            return Err(format!("`{key}[{i}]` ({name}) must be finite, got {v}"));
        }
    }
    Ok(arr)
}

/// Parse and validate one input line (without its line break).
pub fn parse_case(line: &str) -> Result<Case, String> {
    let raw: RawCase = serde_json::from_str(line).map_err(|e| format!("bad JSON: {e}"))?;
    let x = finite_array("x", &X_NAMES, &raw.x)?;
    let u = finite_array("u", &U_NAMES, &raw.u)?;
    let th = finite_array("theta", &THETA_NAMES, &raw.theta)?;
    if !raw.kappa.is_finite() {
        return Err(format!("`kappa` must be finite, got {}", raw.kappa));
    }
    if x[vehicle::ix::V] <= 0.0 {
        return Err(format!(
            "`x[1]` (v) must be positive (the model divides by the speed), got {}",
            x[vehicle::ix::V]
        ));
    }
    for i in 0..2 {
        if th[i] <= 0.0 || th[i] > 2.0 {
            return Err(format!(
                "`theta[{i}]` ({}) must be in (0, 2], got {}",
                THETA_NAMES[i], th[i]
            ));
        }
    }
    for i in 2..4 {
        if th[i] <= 0.0 {
            return Err(format!(
                "`theta[{i}]` ({}) must be positive, got {}",
                THETA_NAMES[i], th[i]
            ));
        }
    }
    Ok(Case {
        x,
        u,
        theta: TireParams::new(th[0], th[1], th[2], th[3]),
        kappa: raw.kappa,
    })
}

/// Evaluate the model on one case. Non-finite results (e.g. on `1 − κ e = 0`, or a path speed
/// of zero for `dxds`) are refused with a message.
pub fn evaluate(veh: &Vehicle, case: &Case) -> Result<Output, String> {
    let forces = vehicle::forces(veh, &case.x, &case.u, &case.theta).to_array();
    let dxdt = vehicle::time_derivative(veh, &case.x, &case.u, &case.theta, case.kappa);
    let dxds = vehicle::path_derivative(veh, &case.x, &case.u, &case.theta, case.kappa);
    let out = Output { forces, dxdt, dxds };
    let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
    if !(finite(&out.forces) && finite(&out.dxdt) && finite(&out.dxds)) {
        return Err(format!(
            "the model is not defined here: its output is not finite \
             (forces {:?}, dxdt {:?}, dxds {:?}); check 1 - kappa*e and the path speed",
            out.forces, out.dxdt, out.dxds
        ));
    }
    Ok(out)
}

/// Parse and evaluate one line.
pub fn eval_line(veh: &Vehicle, line: &str) -> Result<Output, String> {
    evaluate(veh, &parse_case(line)?)
}

/// Evaluate every line of `input`, writing one JSON line per good case to `out` and one
/// `line N: problem` message per bad line to `err`.
///
/// `out` is flushed whenever the input has no more data buffered, so that a large file streams
/// through in big writes while a process feeding one line at a time gets each answer at once.
/// Returns an I/O error only when reading `input` or writing `out`/`err` fails.
pub fn eval_stream(
    veh: &Vehicle,
    input: impl Read,
    mut out: impl Write,
    mut err: impl Write,
) -> io::Result<Summary> {
    let mut reader = BufReader::with_capacity(1 << 16, input);
    let mut out_buf = io::BufWriter::with_capacity(1 << 16, &mut out);
    let mut line = Vec::new();
    let mut summary = Summary::default();
    let mut number = 0usize;
    loop {
        line.clear();
        if reader.read_until(b'\n', &mut line)? == 0 {
            break;
        }
        number += 1;
        let result = match std::str::from_utf8(&line) {
            Ok(text) => {
                let text = text.trim();
                if text.is_empty() {
                    None
                } else {
                    Some(eval_line(veh, text))
                }
            }
            Err(e) => Some(Err(format!("not UTF-8: {e}"))),
        };
        match result {
            None => {}
            Some(Ok(o)) => {
                serde_json::to_writer(&mut out_buf, &o)?;
                out_buf.write_all(b"\n")?;
                summary.good += 1;
            }
            Some(Err(msg)) => {
                // Keep answers and messages in input order on a shared terminal.
                out_buf.flush()?;
                writeln!(err, "line {number}: {msg}")?;
                summary.bad += 1;
            }
        }
        if reader.buffer().is_empty() {
            out_buf.flush()?;
        }
    }
    out_buf.flush()?;
    drop(out_buf);
    out.flush()?;
    Ok(summary)
}

#[cfg(test)]
mod tests {
    use super::*;

    const GOOD: &str = r#"{"x":[0.1,30,0.02,84,100,0.5,0.01,10],"u":[0.05,500,-200],"theta":[1.02,1.08,115e3,280e3],"kappa":0.025}"#;

    fn err_of(line: &str) -> String {
        parse_case(line).unwrap_err()
    }

    #[test]
    fn good_line_parses() {
        let c = parse_case(GOOD).unwrap();
        assert_eq!(c.x[3], 84.0);
        assert_eq!(c.theta, TireParams::new(1.02, 1.08, 115e3, 280e3));
        assert_eq!(c.kappa, 0.025);
    }

    #[test]
    fn messages_name_the_problem() {
        let e = err_of(&GOOD.replace("[0.05,500,-200]", "[0.05,500]"));
        assert!(
            e.contains("`u` must have 3 values") && e.contains("got 2"),
            "{e}"
        );
        let e = err_of(&GOOD.replace("1.02,1.08", "2.5,1.08"));
        assert!(
            e.contains("theta[0]") && e.contains("mu_f") && e.contains("(0, 2]"),
            "{e}"
        );
        let e = err_of(&GOOD.replace("115e3", "0"));
        assert!(
            e.contains("theta[2]") && e.contains("C_f") && e.contains("positive"),
            "{e}"
        );
        let e = err_of(&GOOD.replace("0.1,30,", "0.1,0,"));
        assert!(e.contains("x[1]") && e.contains("positive"), "{e}");
        let e = err_of(&GOOD.replace("0.025", "1e999"));
        assert!(e.contains("bad JSON"), "{e}");
        let e = err_of(&GOOD.replace("\"kappa\"", "\"kapa\""));
        assert!(e.contains("bad JSON") && e.contains("kapa"), "{e}");
        let e = err_of(&GOOD.replace("100,", "null,"));
        assert!(e.contains("bad JSON"), "{e}");
    }

    #[test]
    fn singular_path_speed_is_refused() {
        // 1 − κ e = 0: the path speed is infinite.
        let e = eval_line(
            &model::VehicleConfig::builtin().chassis,
            &GOOD.replace("0.5,0.01,10", "40,0.01,10"),
        )
        .unwrap_err();
        assert!(e.contains("not finite"), "{e}");
    }
}
