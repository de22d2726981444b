//! The offline reference racing line (paper §V, DESIGN.md §3).
//!
//! A periodic full-lap minimum-time problem on the track's centerline, with the same model,
//! the same trapezoidal discretization and the same SQP as the MPC: `N` intervals of
//! `Δs = L/N`, node 0 free and wrapped to node N, `|e| ≤ 5 m` (1 m for the car's half width),
//! the actuator limits and adhesion on both axles (`σ ≤ σ_slip`). Without adhesion the
//! minimum-time lap of the Fiala model is a drift beyond the spin-out limit.
//!
//! The result converts to the [`ReferenceFile`] the MPC, the estimator and the plots load:
//! the racing line as a path of its own, with `x_ref`, `u_ref` and the track edges measured
//! along its normals.

use model::track::{Path, PathError, Track};
use model::vehicle::{iu, ix};
use model::{ActuatorLimits, NU, NX, TireParams, Vehicle};

use crate::ocp::{Iterate, Ocp, OcpSettings, Scaling, Weights};
use crate::qp::clarabel::{ClarabelBackend, ClarabelSettings};
use crate::qp::{InitialNode, SetupError};
use crate::reference::{Reference, ReferenceError, ReferenceFile};
use crate::sqp::{Sqp, SqpSettings, SqpStatus, StepReport};

/// Settings of the racing-line problem.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RacingLineSettings {
    /// Intervals around the lap (`Δs = L / N`).
    pub intervals: usize,
    /// Largest lateral offset of the CG from the centerline \[m\].
    pub max_offset_m: f64,
    /// Regularization: control-rate weights `W` (per squared unit per m²) and `R`.
    pub weights: Weights,
    pub proximal: f64,
    pub sqp: SqpSettings,
    /// Converged when, over `stall_window` iterations, the lap time changed by less than
    /// `stall_tol_s` and the largest scaled defect is below `tol_defect` (the Gauss–Newton SQP
    /// converges only linearly on this problem: see docs/racing_line.md); bounds and adhesion
    /// must then hold to `tol_defect` as well.
    pub stall_window: usize,
    pub stall_tol_s: f64,
    pub tol_defect: f64,
    /// Spacing of the samples of the reference written to file \[m\].
    pub reference_grid_m: f64,
}

impl Default for RacingLineSettings {
    fn default() -> Self {
        Self {
            intervals: 200,
            max_offset_m: 5.0,
            weights: Weights {
                q: [0.0; NX],
                r: [0.0; NU],
                // Smooth controls: 0.05 rad or 1 kN m of change over 3 m cost ≈ 1e-3 s.
                w: [4.0, 1e-8, 1e-8],
                time: 1.0,
            },
            proximal: 1e-3,
            sqp: SqpSettings {
                max_iterations: 300,
                tol_step: 1e-6,
                tol_feasibility: 1e-7,
                ..SqpSettings::default()
            },
            stall_window: 10,
            stall_tol_s: 1e-6,
            tol_defect: 1e-5,
            reference_grid_m: 0.5,
        }
    }
}

/// Why the racing line could not be computed.
#[derive(Debug, thiserror::Error)]
pub enum RacingLineError {
    #[error("racing-line problem setup: {0}")]
    Setup(#[from] SetupError),
    #[error(
        "racing-line SQP did not converge: {status:?} after {iterations} iterations (QP: {qp:?}, max defect {defect:e})"
    )]
    NotConverged {
        status: SqpStatus,
        iterations: usize,
        qp: crate::qp::QpStatus,
        defect: f64,
    },
    #[error("racing-line path: {0}")]
    Path(#[from] PathError),
    #[error("racing-line reference: {0}")]
    Reference(#[from] ReferenceError),
}

/// The converged racing line on the centerline grid.
#[derive(Clone, Debug, PartialEq)]
pub struct RacingLine {
    /// Centerline lap length \[m\] and node spacing \[m\].
    pub lap_m: f64,
    pub ds_m: f64,
    /// States relative to the centerline at the `N + 1` nodes (`t` from 0 to the lap time).
    pub x: Vec<[f64; NX]>,
    /// Controls at the nodes.
    pub u: Vec<[f64; NU]>,
    /// Lap time \[s\].
    pub lap_time_s: f64,
    /// SQP iterations used and the last report.
    pub iterations: usize,
    pub report: StepReport,
    /// The tire parameters it was computed for.
    pub theta: TireParams,
}

/// The centerline as a reference: its curvature, no state or control reference, bounds
/// `±max_offset`.
fn centerline_reference(
    track: &Track,
    max_offset_m: f64,
    grid_m: f64,
) -> Result<Reference, ReferenceError> {
    let lap = track.lap_length();
    let n = (lap / grid_m).ceil() as usize;
    let kappa = (0..n)
        .map(|j| track.centerline.kappa(j as f64 * lap / n as f64))
        .collect();
    Reference::new(
        lap,
        kappa,
        vec![[0.0; NX]; n],
        vec![[0.0; NU]; n],
        vec![-max_offset_m; n],
        vec![max_offset_m; n],
    )
}

/// An initial guess: the centerline at a curvature-limited speed profile (80% of the
/// point-mass cornering speed, ±4 m/s² between), in steady-state cornering.
fn initial_guess(veh: &Vehicle, theta: &TireParams, track: &Track, ocp: &Ocp) -> Iterate {
    let dims = *ocp.dims();
    let n = dims.horizon;
    let ds = ocp.settings().ds_m;
    let mu = theta.mu_f.min(theta.mu_r);
    let mut v: Vec<f64> = (0..=n)
        .map(|k| {
            let kappa = track.centerline.kappa(k as f64 * ds).abs().max(1e-4);
            (0.8 * (mu * veh.g / kappa).sqrt()).min(30.0)
        })
        .collect();
    // Forward and backward passes with ±4 m/s², twice around for periodicity.
    for _ in 0..2 {
        for k in 1..=n {
            v[k] = v[k].min((v[k - 1].powi(2) + 2.0 * 4.0 * ds).sqrt());
        }
        v[0] = v[0].min(v[n]);
        for k in (0..n).rev() {
            v[k] = v[k].min((v[k + 1].powi(2) + 2.0 * 4.0 * ds).sqrt());
        }
        v[n] = v[n].min(v[0]);
    }
    let mut it = Iterate::new(&dims);
    let mut t = 0.0;
    for k in 0..=n {
        if k > 0 {
            t += 2.0 * ds / (v[k - 1] + v[k]);
        }
        let kappa = track.centerline.kappa(k as f64 * ds);
        let mut x = [0.0; NX];
        x[ix::R] = kappa * v[k];
        x[ix::V] = v[k];
        x[ix::OMEGA_R] = v[k] / veh.r_w;
        x[ix::T] = t;
        it.x[dims.node(0, k)] = x;
        let mut u = [0.0; NU];
        u[iu::DELTA] = veh.wheelbase() * kappa;
        let accel = if k < n {
            (v[k + 1].powi(2) - v[k].powi(2)) / (2.0 * ds)
        } else {
            0.0
        };
        let force = veh.m * accel;
        if force >= 0.0 {
            u[iu::TAU_R] = force * veh.r_w;
        } else {
            u[iu::TAU_R] = 0.5 * force * veh.r_w;
            u[iu::TAU_BF] = 0.5 * force * veh.r_w;
        }
        it.u[k] = ocp.limits().clamp(u);
    }
    it
}

/// Solve the periodic minimum-time lap for `theta` on `track`.
pub fn solve(
    veh: &Vehicle,
    limits: &ActuatorLimits,
    theta: &TireParams,
    track: &Track,
    settings: &RacingLineSettings,
) -> Result<RacingLine, RacingLineError> {
    solve_with(veh, limits, theta, track, settings, |_, _| {})
}

/// [`solve`], reporting every SQP iteration to `on_step` (for progress output).
pub fn solve_with(
    veh: &Vehicle,
    limits: &ActuatorLimits,
    theta: &TireParams,
    track: &Track,
    settings: &RacingLineSettings,
    on_step: impl FnMut(usize, &StepReport),
) -> Result<RacingLine, RacingLineError> {
    let lap = track.lap_length();
    let ds = lap / settings.intervals as f64;
    let ocp_settings = OcpSettings {
        horizon: settings.intervals,
        ds_m: ds,
        weights: settings.weights,
        proximal: settings.proximal,
        adhesion: true,
        initial: InitialNode::Periodic,
        alpha: 1.0,
        cvar_slack_weight: 0.0,
        track_slack_weight: 0.0,
    };
    let mut ocp = Ocp::new(
        *veh,
        *limits,
        vec![*theta],
        ocp_settings,
        Scaling::default(),
    )?;
    let reference = centerline_reference(track, settings.max_offset_m, settings.reference_grid_m)?;
    let mut it = initial_guess(veh, theta, track, &ocp);
    let mut sqp: Sqp<ClarabelBackend> = Sqp::new(&ocp, &ClarabelSettings::default(), settings.sqp)?;
    let mut on_step = on_step;
    let mut history = vec![f64::INFINITY; settings.stall_window.max(1)];
    let mut iterations = 0;
    let report = loop {
        let report = sqp.step(&mut ocp, &mut it, &reference);
        iterations += 1;
        on_step(iterations, &report);
        let slot = iterations % history.len();
        let old = history[slot];
        history[slot] = report.eval.cost;
        let stalled = (old - report.eval.cost).abs() < settings.stall_tol_s
            && report.eval.max_defect < settings.tol_defect
            && report.eval.max_infeasibility < settings.tol_defect;
        if report.status == SqpStatus::Converged || report.status == SqpStatus::QpFailed || stalled
        {
            break StepReport {
                status: if report.status == SqpStatus::QpFailed {
                    report.status
                } else {
                    SqpStatus::Converged
                },
                ..report
            };
        }
        if iterations >= settings.sqp.max_iterations {
            break report;
        }
    };
    if report.status != SqpStatus::Converged {
        return Err(RacingLineError::NotConverged {
            status: report.status,
            iterations,
            qp: report.qp_status,
            defect: report.eval.max_defect,
        });
    }
    let n = settings.intervals;
    let x: Vec<[f64; NX]> = (0..=n).map(|k| it.x[ocp.dims().node(0, k)]).collect();
    Ok(RacingLine {
        lap_m: lap,
        ds_m: ds,
        lap_time_s: x[n][ix::T],
        u: it.u.clone(),
        x,
        iterations,
        report,
        theta: *theta,
    })
}

impl RacingLine {
    /// The reference file: the line as a path of its own (a periodic spline through the CG
    /// positions), reference states and controls interpolated onto a uniform grid of that
    /// path's arc length, and the distances along its normals to the track edges.
    pub fn to_reference_file(
        &self,
        track: &Track,
        grid_m: f64,
    ) -> Result<ReferenceFile, RacingLineError> {
        let n = self.x.len() - 1;
        let points: Vec<(f64, f64)> = (0..n)
            .map(|k| {
                let p = track
                    .centerline
                    .pose(k as f64 * self.ds_m, self.x[k][ix::E]);
                (p.x, p.y)
            })
            .collect();
        let path = Path::from_points_periodic(&points, grid_m)?;
        let lap_ref = path.length();
        // Arc length of each node along the new path (monotone, starting near 0).
        let mut s_nodes = Vec::with_capacity(n + 1);
        let mut hint = None;
        for &(px, py) in &points {
            let p = path.project(px, py, hint);
            hint = Some(p.s);
            s_nodes.push(p.s);
        }
        let offset = s_nodes[0];
        let mut unwrapped = Vec::with_capacity(n + 1);
        let mut prev = 0.0;
        for s in &s_nodes {
            let mut d = path.wrap(s - offset);
            while d < prev - 0.5 * lap_ref {
                d += lap_ref;
            }
            unwrapped.push(d);
            prev = d;
        }
        unwrapped.push(lap_ref);
        let samples = (lap_ref / grid_m).ceil() as usize;
        let mut file = ReferenceFile::empty(samples, lap_ref, self.lap_time_s, self.theta);
        let mut seg = 0;
        for j in 0..samples {
            let s = j as f64 * lap_ref / samples as f64;
            while seg + 1 < n && unwrapped[seg + 1] <= s {
                seg += 1;
            }
            let (a, b) = (unwrapped[seg], unwrapped[seg + 1]);
            let w = ((s - a) / (b - a)).clamp(0.0, 1.0);
            let (ka, kb) = (seg, (seg + 1).min(n));
            let mut x: [f64; NX] =
                std::array::from_fn(|r| self.x[ka][r] * (1.0 - w) + self.x[kb][r] * w);
            // On its own path the line has no lateral or heading deviation.
            x[ix::E] = 0.0;
            x[ix::D_PHI] = 0.0;
            let u: [f64; NU] =
                std::array::from_fn(|r| self.u[ka][r] * (1.0 - w) + self.u[kb][r] * w);
            let s_path = path.wrap(s + offset);
            let pose = path.pose(s_path, 0.0);
            let (left, right) = edge_distances(track, &path, s_path);
            file.set_sample(
                j,
                pose.x,
                pose.y,
                pose.psi,
                path.kappa(s_path),
                x,
                u,
                left,
                right,
            );
        }
        Ok(file)
    }
}

/// Distances \[m\] along the path's left normal at `s` to the track's left (`> 0`) and right
/// (`< 0`) edges, found by bisection on the centerline offset.
pub fn edge_distances(track: &Track, path: &Path, s: f64) -> (f64, f64) {
    let p = path.pose(s, 0.0);
    let (sn, cn) = p.psi.sin_cos();
    let offset_at = |lambda: f64, hint: f64| {
        let q = track
            .centerline
            .project(p.x - lambda * sn, p.y + lambda * cn, Some(hint));
        q.n
    };
    let hint = track.centerline.project(p.x, p.y, None).s;
    let w = track.half_width_m;
    let solve_side = |target: f64, dir: f64| {
        let (mut lo, mut hi) = (0.0_f64, dir * 4.0 * w);
        for _ in 0..60 {
            let mid = 0.5 * (lo + hi);
            if (offset_at(mid, hint) - target) * dir < 0.0 {
                lo = mid;
            } else {
                hi = mid;
            }
        }
        0.5 * (lo + hi)
    };
    (solve_side(w, 1.0), solve_side(-w, -1.0))
}
