//! The actuator: the newest plan, interpolated at the dead-reckoned `s`, at 1 kHz.

use core::convert::Infallible;
use core::fmt;

use controller::lqr::GainSchedule;
use model::vehicle::split_rear_torque;
use shared_types::rt::Task;
use shared_types::{
    ActuatorCommand, CONTROL_DIM, CommandMode, Header, MessageError, Plan, Source, StateValidity,
    VehicleState, control_index, plan_flags,
};

use crate::feedback;
use crate::safe_stop::{SafeStop, StopPath, StopState};
use crate::settings::{ActuatorSettings, SettingsError};

/// Nanoseconds per second.
const NS_PER_S: f64 = 1e9;

/// Why [`Actuator::set_plan`] ignored a plan (the previous plan stays in force). `Copy + Eq`,
/// no heap data.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum PlanReject {
    /// The plan failed [`Plan::validate`] (a NaN, `n_nodes` outside `2..=N_NODES_MAX`,
    /// `ds_m ≤ 0`, a positive front brake, a bad header or status byte).
    Invalid(MessageError),
    /// Not newer than the plan in force: `(ins_stamp_ns, header.seq)` not greater.
    NotNewer,
    /// `ins_stamp_ns` lies after `now`: its age would read 0 and it would never expire.
    FromFuture,
}

impl PlanReject {
    /// A code for [`Health::last_error_code`](shared_types::Health::last_error_code): the
    /// variant's position plus one (0 means no error).
    #[inline]
    pub const fn code(self) -> u32 {
        match self {
            Self::Invalid(_) => 1,
            Self::NotNewer => 2,
            Self::FromFuture => 3,
        }
    }
}

impl fmt::Display for PlanReject {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Invalid(e) => write!(f, "PlanReject::Invalid: {e}"),
            Self::NotNewer => write!(f, "PlanReject::NotNewer"),
            Self::FromFuture => write!(f, "PlanReject::FromFuture"),
        }
    }
}

impl core::error::Error for PlanReject {}

/// Counters since construction, for health reports (read outside the deadline).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ActuatorStats {
    /// [`Actuator::step`] calls.
    pub ticks: u64,
    /// Steps per [`CommandMode`], indexed by its discriminant.
    pub mode_ticks: [u64; 4],
    /// Plans taken by [`Actuator::set_plan`].
    pub plans_accepted: u64,
    /// Plans ignored by [`Actuator::set_plan`].
    pub plans_rejected: u64,
    /// The last reason a plan was ignored.
    pub last_plan_reject: Option<PlanReject>,
    /// States passed to [`Actuator::step`] that failed validation or were not
    /// [`StateValidity::Valid`] (repeats of the newest state are not counted).
    pub states_rejected: u64,
    /// Times the actuator entered [`CommandMode::Fallback`].
    pub fallback_episodes: u64,
    /// Time spent in [`CommandMode::Fallback`] in finished episodes (ns); the running one is
    /// added by [`Actuator::time_in_fallback_ns`].
    pub fallback_ns: u64,
    /// Time (ns of the step clock) of the first [`CommandMode::Fallback`] step, if any: with
    /// a process clock, the time to fallback after a peer died.
    pub first_fallback_ns: Option<u64>,
    /// Time of the first [`CommandMode::Tracking`] step after the first fallback, if any.
    pub first_tracking_after_fallback_ns: Option<u64>,
}

/// What the actuator keeps of the newest valid state.
#[derive(Debug, Clone, Copy, PartialEq)]
struct StateSnap {
    ins_stamp_ns: u64,
    s: f64,
    v: f64,
    e: f64,
    d_phi: f64,
    r: f64,
    beta: f64,
    omega_r: f64,
    d_fz: f64,
}

/// Plans to actuator commands at 1 kHz (DESIGN.md §5).
///
/// Each [`Actuator::step`] at `now`:
///
/// 1. **State.** A passed state is kept if it validates, is
///    [`StateValidity::Valid`] and is newer (`ins_stamp_ns`) than the one kept.
/// 2. **Dead reckoning.** `s(now) = s + v cos Δφ · Δt` from the newest state,
///    `Δt = now − ins_stamp_ns` capped at [`ActuatorSettings::max_dead_reckoning_ns`]. The
///    exact progress rate has the factor `1 / (1 − κ e)`; the actuator has no path, and over
///    the 4–10 ms between states the neglect is ≤ 12 % of ≤ 0.3 m (`|κ e| ≤ 5/40` on the
///    oval), i.e. centimetres against a 3 m node spacing. Without any state yet, `s` is the
///    plan's `s0_m`. Beyond the cap the estimator is taken as silent (**blind**): `s` and
///    `v` are integrated on from the newest state, `v` falling at the deceleration of the
///    actuator's own brake commands.
/// 3. **Mode** from the plan's age `now − plan.ins_stamp_ns` (the age of the state it was
///    computed from): `≤ stale_after_ns` → [`CommandMode::Tracking`]; `≤ expire_after_ns` →
///    [`CommandMode::Stale`]; beyond → [`CommandMode::Fallback`]; no plan yet →
///    [`CommandMode::NoPlan`]. A plan the controller kept or shifted (status `QpFailed`,
///    `Held`, …) keeps its original `ins_stamp_ns`, so it ages on; a fresh plan returns to
///    `Tracking` at once.
/// 4. **Controls.**
///    - `Tracking`, `Stale`: the plan's controls interpolated linearly at `s` ([`control_at`],
///      held beyond the ends); for a plan flagged [`plan_flags::FEEDBACK`], plus its
///      feedback law `−K(s) (x − x̄(s))` ([`Actuator::set_plan_feedback`]; not while blind).
///    - `Fallback`: the [`SafeStop`] on the newest state (dead-reckoned `s`; blind, a car on
///      the stop's target path at the dead-reckoned `s` and `v`, braked at the friction
///      circle's limit rather than the base deceleration): engine off,
///      braking from [`ActuatorSettings::fallback_decel_mps2`] up to what the friction circle
///      allows, in time for the curvature ahead (a braking-speed profile along the reference
///      path), split so that the rear does not lock; steering along the reference path
///      (curvature feed-forward and preview feedback), blended from the last plan's `δ(s)`
///      over [`SafeStopSettings::blend_s`](crate::SafeStopSettings::blend_s). While the
///      last plan still covers `s` its braking is a floor, and (with
///      [`SafeStopSettings::follow_plan`](crate::SafeStopSettings::follow_plan)) its
///      steering is kept while the car is above the braking-speed profile and not sliding;
///      beyond the plan's end the safe stop needs nothing of it.
///    - `NoPlan`: braking at [`ActuatorSettings::no_plan_decel_mps2`] (default 0: zero
///      torque), steering straight plus the lateral hold
///      ([`ActuatorSettings::hold_gain_e_radpm`]).
///
///    Then clamped to [`ActuatorSettings::limits`], and the rear torque split into engine
///    `≥ 0` and rear brake `≤ 0` ([`split_rear_torque`]).
///
/// The command's header is `(Source::Actuator, seq = 1, 2, …, stamp = now)`; `plan_seq` and
/// `plan_age_ns` name the plan (0 and `u64::MAX` in `NoPlan`); `s_m` is the dead-reckoned
/// `s`. Time in fallback is counted from the first `Fallback` step of an episode to the
/// first step that is not ([`Actuator::time_in_fallback_ns`]); `NoPlan` is start-up, not
/// fallback, and is not counted.
///
/// Nothing here allocates after [`Actuator::new`] (pinned by `tests/no_alloc.rs`); the plan
/// in force is copied into a buffer owned by the actuator.
#[derive(Debug, Clone)]
pub struct Actuator {
    settings: ActuatorSettings,
    /// The fallback's controller, with its tables for the reference path.
    safe_stop: SafeStop,
    /// No-plan braking `(τ_comb,r, τ_brakes,f)` (N m).
    no_plan_brake: (f64, f64),
    /// The plan in force, if any (boxed: 5.8 kB, copied into in place).
    plan: Box<Plan>,
    has_plan: bool,
    state: Option<StateSnap>,
    seq: u64,
    mode: CommandMode,
    /// Start of the running fallback episode.
    fallback_since_ns: Option<u64>,
    /// When the running fallback episode began to blend its steering from the plan's.
    blend_since_ns: Option<u64>,
    stats: ActuatorStats,
    /// Dead reckoning without states: `(t_ns, s, v)` integrated from the newest state once it
    /// is older than `max_dead_reckoning_ns`, `v` falling at the commanded braking.
    blind: Option<(u64, f64, f64)>,
    /// Deceleration the last command asked of the brakes (m/s², ≥ 0).
    last_decel_mps2: f64,
    /// The gains `K(s)` of the plans' feedback law `u = ū(s) − K(s) (x − x̄(s))`, applied to
    /// plans flagged [`plan_flags::FEEDBACK`].
    feedback: Option<GainSchedule>,
}

impl Actuator {
    /// An actuator with no plan yet, whose safe stop follows the shipped racing line
    /// ([`StopPath::builtin`]); see [`Actuator::with_path`] for another reference.
    ///
    /// # Errors
    ///
    /// The first bad setting ([`ActuatorSettings::validate`]).
    pub fn new(settings: ActuatorSettings) -> Result<Self, SettingsError> {
        Self::with_path(settings, StopPath::builtin())
    }

    /// An actuator with no plan yet, whose safe stop follows `path` — the reference the
    /// states' `(s, e, Δφ)` refer to (the estimator's and the controller's). Allocates the
    /// safe stop's tables; nothing after this does.
    ///
    /// # Errors
    ///
    /// The first bad setting ([`ActuatorSettings::validate`]).
    pub fn with_path(settings: ActuatorSettings, path: &StopPath) -> Result<Self, SettingsError> {
        settings.validate()?;
        Ok(Self {
            safe_stop: SafeStop::new(settings.safe_stop, settings.vehicle, settings.limits, path)?,
            no_plan_brake: settings.braking_torques(settings.no_plan_decel_mps2),
            settings,
            plan: Box::default(),
            has_plan: false,
            state: None,
            seq: 0,
            mode: CommandMode::NoPlan,
            fallback_since_ns: None,
            blend_since_ns: None,
            stats: ActuatorStats::default(),
            feedback: None,
            blind: None,
            last_decel_mps2: 0.0,
        })
    }

    /// The gains `K(s)` with which plans flagged [`plan_flags::FEEDBACK`] are tracked:
    /// between plans the car is driven back onto the plan's predicted states,
    /// `u = ū(s) − K(s) (x − x̄(s))`, the law the risk-averse MPC assumes for its particles
    /// (paper eq. 7). Without gains (`None`, the default) every plan's controls are applied
    /// alone. See [`plan_feedback_gains`](crate::plan_feedback_gains) for the gains.
    pub fn set_plan_feedback(&mut self, gains: Option<GainSchedule>) {
        self.feedback = gains;
    }

    /// The settings.
    pub fn settings(&self) -> &ActuatorSettings {
        &self.settings
    }

    /// The fallback's safe stop.
    pub fn safe_stop(&self) -> &SafeStop {
        &self.safe_stop
    }

    /// Counters since construction.
    pub fn stats(&self) -> &ActuatorStats {
        &self.stats
    }

    /// The plan in force, if any.
    pub fn plan(&self) -> Option<&Plan> {
        self.has_plan.then_some(&*self.plan)
    }

    /// The mode of the last step ([`CommandMode::NoPlan`] before the first).
    pub fn mode(&self) -> CommandMode {
        self.mode
    }

    /// Total time spent in [`CommandMode::Fallback`] up to `now_ns` (ns): finished episodes
    /// plus the running one.
    pub fn time_in_fallback_ns(&self, now_ns: u64) -> u64 {
        self.stats.fallback_ns
            + self
                .fallback_since_ns
                .map_or(0, |t0| now_ns.saturating_sub(t0))
    }

    /// Takes `plan` if it is valid ([`Plan::validate`]), not from the future of `now_ns`, and
    /// newer than the plan in force (`(ins_stamp_ns, header.seq)` greater). Otherwise the plan
    /// in force stays.
    ///
    /// # Errors
    ///
    /// Why the plan was ignored.
    pub fn set_plan(&mut self, plan: &Plan, now_ns: u64) -> Result<(), PlanReject> {
        let verdict = if let Err(e) = plan.validate() {
            Err(PlanReject::Invalid(e))
        } else if plan.ins_stamp_ns > now_ns {
            Err(PlanReject::FromFuture)
        } else if self.has_plan
            && (plan.ins_stamp_ns, plan.header.seq)
                <= (self.plan.ins_stamp_ns, self.plan.header.seq)
        {
            Err(PlanReject::NotNewer)
        } else {
            Ok(())
        };
        match verdict {
            Ok(()) => {
                *self.plan = *plan;
                self.has_plan = true;
                self.stats.plans_accepted += 1;
            }
            Err(e) => {
                self.stats.plans_rejected += 1;
                self.stats.last_plan_reject = Some(e);
            }
        }
        verdict
    }

    /// One 1 kHz tick at `now_ns` with the state that arrived since the last tick, if any;
    /// writes every field of `out` (see the type's docs).
    pub fn step(&mut self, now_ns: u64, state: Option<&VehicleState>, out: &mut ActuatorCommand) {
        if let Some(st) = state {
            self.take_state(st);
        }
        let mode = if !self.has_plan {
            CommandMode::NoPlan
        } else {
            let age = now_ns.saturating_sub(self.plan.ins_stamp_ns);
            if age <= self.settings.stale_after_ns {
                CommandMode::Tracking
            } else if age <= self.settings.expire_after_ns {
                CommandMode::Stale
            } else {
                CommandMode::Fallback
            }
        };

        let cap = self.settings.max_dead_reckoning_ns;
        let s = match (&self.state, self.has_plan) {
            (Some(st), _) if now_ns.saturating_sub(st.ins_stamp_ns) > cap => {
                // The estimator is silent: keep moving along the path at the speed the
                // commanded braking leaves, so the safe stop steers for the curve the car is
                // in, not for where the last state was.
                let (t0, s0, v0) = *self.blind.get_or_insert((
                    st.ins_stamp_ns + cap,
                    st.s + st.v * st.d_phi.cos() * (cap as f64 / NS_PER_S),
                    st.v,
                ));
                let dt = now_ns.saturating_sub(t0) as f64 / NS_PER_S;
                let v = (v0 - self.last_decel_mps2 * dt).max(0.0);
                let s = s0 + 0.5 * (v0 + v) * dt;
                self.blind = Some((now_ns, s, v));
                s
            }
            (Some(st), _) => {
                self.blind = None;
                let dt_ns = now_ns.saturating_sub(st.ins_stamp_ns);
                st.s + st.v * st.d_phi.cos() * (dt_ns as f64 / NS_PER_S)
            }
            (None, true) => self.plan.s0_m,
            (None, false) => 0.0,
        };

        let u = match mode {
            CommandMode::Tracking | CommandMode::Stale => {
                let mut u = control_at(&self.plan, s);
                if self.plan.flags & plan_flags::FEEDBACK != 0
                    && self.blind.is_none()
                    && let (Some(gains), Some(st)) = (&self.feedback, &self.state)
                {
                    let x = [st.r, st.v, st.beta, st.omega_r, st.d_fz, st.e, st.d_phi];
                    let du = feedback::correction(gains, &self.plan, s, &x);
                    for (ui, dui) in u.iter_mut().zip(du) {
                        *ui += dui;
                    }
                }
                u
            }
            CommandMode::Fallback => {
                let u_plan = control_at(&self.plan, s);
                let plan_end = self.plan.s0_m + (self.plan.nodes() - 1) as f64 * self.plan.ds_m;
                let plan_brake = (s <= plan_end).then_some((
                    u_plan[control_index::TAU_COMB_R_NM],
                    u_plan[control_index::TAU_BRAKE_F_NM],
                ));
                // The steering blends from the plan's once the plan no longer covers the
                // road, the car is down to the safe stop's profile, or it slides (|β| beyond
                // `slide_rad`: the plan no longer describes the car); at once
                // unless `follow_plan` is set.
                let set = &self.settings.safe_stop;
                let plan_holds = self.state.is_some_and(|st| {
                    st.v > self.safe_stop.profile_at(s) && st.beta.abs() <= set.slide_rad
                });
                if self.blend_since_ns.is_none()
                    && !(set.follow_plan && plan_holds && s <= plan_end)
                {
                    self.blend_since_ns = Some(now_ns);
                }
                let since_s = self
                    .blend_since_ns
                    .map_or(0.0, |t0| now_ns.saturating_sub(t0) as f64 / NS_PER_S);
                let st = match (self.blind, self.state) {
                    (Some((_, _, v)), _) => Some(self.safe_stop.on_target(s, v)),
                    (None, st) => st.map(|st| StopState {
                        s,
                        v: st.v,
                        e: st.e,
                        d_phi: st.d_phi,
                        r: st.r,
                        beta: st.beta,
                        omega_r: st.omega_r,
                    }),
                };
                self.safe_stop
                    .step(
                        st.as_ref(),
                        since_s,
                        u_plan[control_index::DELTA_RAD],
                        // Blind, every metre travelled adds to the error: brake as hard as the
                        // friction circle allows.
                        if self.blind.is_some() {
                            self.safe_stop.max_decel(0.0)
                        } else {
                            self.settings.fallback_decel_mps2
                        },
                        plan_brake,
                    )
                    .0
            }
            CommandMode::NoPlan => {
                let (rear, front) = self.no_plan_brake;
                [self.lateral_hold(), rear, front]
            }
        };
        let [delta, tau_comb_r, tau_brake_f] = self.settings.limits.clamp(u);
        let (tau_engine, tau_brake_r) = split_rear_torque(tau_comb_r);
        // The brakes' share of the deceleration (the blind dead reckoning's; drag neglected,
        // so the speed is overestimated, never under).
        let veh = &self.settings.vehicle;
        self.last_decel_mps2 = -(tau_brake_r + tau_brake_f) / (veh.r_w * veh.m);

        // Fallback time.
        match (mode == CommandMode::Fallback, self.fallback_since_ns) {
            (true, None) => {
                self.fallback_since_ns = Some(now_ns);
                self.stats.fallback_episodes += 1;
                self.stats.first_fallback_ns.get_or_insert(now_ns);
            }
            (false, Some(t0)) => {
                self.stats.fallback_ns += now_ns.saturating_sub(t0);
                self.fallback_since_ns = None;
                self.blend_since_ns = None;
            }
            _ => {}
        }
        if mode == CommandMode::Tracking
            && self.stats.first_fallback_ns.is_some()
            && self.stats.first_tracking_after_fallback_ns.is_none()
        {
            self.stats.first_tracking_after_fallback_ns = Some(now_ns);
        }
        self.mode = mode;
        self.stats.ticks += 1;
        self.stats.mode_ticks[mode.as_u8() as usize] += 1;

        self.seq += 1;
        let (plan_seq, plan_age_ns) = if self.has_plan {
            (
                self.plan.header.seq,
                now_ns.saturating_sub(self.plan.ins_stamp_ns),
            )
        } else {
            (0, u64::MAX)
        };
        *out = ActuatorCommand {
            header: Header::new(Source::Actuator, self.seq, now_ns),
            delta_rad: delta,
            tau_engine_nm: tau_engine,
            tau_brake_r_nm: tau_brake_r,
            tau_brake_f_nm: tau_brake_f,
            tau_comb_r_nm: tau_comb_r,
            s_m: s,
            plan_seq,
            plan_age_ns,
            mode: mode.as_u8(),
            reserved: [0; 7],
        };
    }

    /// Keeps `st` if it is valid and newer than the state kept.
    fn take_state(&mut self, st: &VehicleState) {
        if st.validate().is_err() || st.validity() != Ok(StateValidity::Valid) {
            self.stats.states_rejected += 1;
            return;
        }
        if self
            .state
            .is_some_and(|kept| st.ins_stamp_ns <= kept.ins_stamp_ns)
        {
            return;
        }
        self.state = Some(StateSnap {
            ins_stamp_ns: st.ins_stamp_ns,
            s: st.s_m,
            v: st.speed_mps,
            e: st.e_m,
            d_phi: st.dphi_rad,
            r: st.yaw_rate_radps,
            beta: st.sideslip_rad,
            omega_r: st.omega_r_radps,
            d_fz: st.d_fz_n,
        });
    }

    /// The lateral hold's steering correction from the newest state (rad; 0 without one).
    fn lateral_hold(&self) -> f64 {
        let set = &self.settings;
        self.state.map_or(0.0, |st| {
            -(set.hold_gain_e_radpm * st.e + set.hold_gain_dphi * st.d_phi)
                .clamp(-set.hold_max_rad, set.hold_max_rad)
        })
    }
}

/// The controls of `plan` at arc length `s` (m): linear interpolation between the nodes at
/// `s0_m + k ds_m`, held at the first node before `s0_m` and at the last beyond the end.
///
/// `plan` must have passed [`Plan::validate`] (`n_nodes ≥ 2`, finite `ds_m > 0`); `s` must be
/// finite.
pub fn control_at(plan: &Plan, s: f64) -> [f64; CONTROL_DIM] {
    row_at(plan, &plan.controls, s)
}

/// Row `rows` (the plan's controls or states) of `plan` at `s` (m), interpolated linearly
/// between the nodes and held beyond the ends.
pub(crate) fn row_at<const D: usize>(plan: &Plan, rows: &[[f64; D]], s: f64) -> [f64; D] {
    let n = plan.nodes();
    debug_assert!(n >= 2 && plan.ds_m > 0.0, "row_at on an unvalidated plan");
    let last = (n - 1) as f64;
    let p = ((s - plan.s0_m) / plan.ds_m).clamp(0.0, last);
    let k = (p.floor() as usize).min(n - 2);
    let w = p - k as f64;
    let (a, b) = (&rows[k], &rows[k + 1]);
    core::array::from_fn(|i| a[i] * (1.0 - w) + b[i] * w)
}

/// Input of one [`Task::step`] of the [`Actuator`]: the tick's time and the state that
/// arrived since the last tick, if any. Plans go in through [`Actuator::set_plan`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tick {
    /// The tick's time (ns of `CLOCK_MONOTONIC`, or the lock-step clock).
    pub now_ns: u64,
    /// The state that arrived since the last tick.
    pub state: Option<VehicleState>,
}

impl Task for Actuator {
    type In = Tick;
    type Out = ActuatorCommand;
    type Error = Infallible;

    /// [`Actuator::step`]; never fails.
    fn step(&mut self, input: &Tick, out: &mut ActuatorCommand) -> Result<(), Infallible> {
        Actuator::step(self, input.now_ns, input.state.as_ref(), out);
        Ok(())
    }
}
