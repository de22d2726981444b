//! Fault injection for the lock-step runner: what can go wrong between the INS, the estimator,
//! the controller and the actuator ([`FaultPlan`], TOML-able), how the runner injects it
//! ([`Injector`]), and what a faulted run measured ([`FaultReport`]).
//!
//! **Controller faults** act on the planner's ticks: a dropped tick computes and publishes
//! nothing (the actuator's plan ages); a burst drops every tick of a window; a kill stops the
//! controller from a time on and an optional restart brings it back cold (warm start
//! forgotten, primed again on the first valid state); a stall makes one tick's plan arrive
//! `delay_ms` late, the controller busy (no ticks) until then.
//!
//! **Estimator faults** act on the INS samples before the estimator: dropouts (no sample),
//! NaN fields (one field per sample, in turn), garbage (every field random bits), position
//! jumps (`(x, y)` offset) and out-of-order stamps (a replay of a sample older than the
//! newest delivered one).
//!
//! A window starts at a time, at the first crossing of a centerline position, or at the first
//! crossing after a time ([`At`]); windows are resolved while the run goes.

use serde::{Deserialize, Serialize};
use shared_types::InsSample;

/// Where a fault window starts: at `t_s` [s], at the first crossing of the centerline
/// position `s_m` [m, in `[0, L)`], or (both given) at the first crossing of `s_m` at or after
/// `t_s`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct At {
    /// Simulated time [s].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub t_s: Option<f64>,
    /// Centerline arc length [m] (taken modulo the lap).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub s_m: Option<f64>,
}

impl At {
    /// At time `t_s` [s].
    pub fn time(t_s: f64) -> Self {
        Self {
            t_s: Some(t_s),
            s_m: None,
        }
    }

    /// At the first crossing of centerline position `s_m` [m] at or after `t_s` [s].
    pub fn position_after(s_m: f64, t_s: f64) -> Self {
        Self {
            t_s: Some(t_s),
            s_m: Some(s_m),
        }
    }

    fn validate(&self, what: &'static str) -> Result<(), FaultError> {
        if self.t_s.is_none() && self.s_m.is_none() {
            return Err(FaultError::new(what, "needs `t_s`, `s_m` or both"));
        }
        if let Some(t) = self.t_s {
            non_negative(what, "t_s", t)?;
        }
        if let Some(s) = self.s_m {
            non_negative(what, "s_m", s)?;
        }
        Ok(())
    }
}

/// A window of missing plans: every controller tick in `[start, start + duration_s)` is lost.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Burst {
    pub at: At,
    /// Length [s].
    pub duration_s: f64,
}

/// One stalled tick: the first tick at or after `at` delivers its plan `delay_ms` [ms] later
/// than normal; the controller runs no other tick meanwhile.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Stall {
    pub at: At,
    /// Extra delay [ms].
    pub delay_ms: f64,
}

/// The controller killed at `at`; restarted `restart_after_s` [s] later if given (cold: the
/// warm start is forgotten and primed again on the first valid state).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Kill {
    pub at: At,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub restart_after_s: Option<f64>,
}

/// Faults of the controller's ticks.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControllerFaults {
    /// Drop every k-th tick (0: none).
    pub drop_every: u32,
    /// Drop each tick with this probability, in `[0, 1]` (seeded by [`FaultPlan::seed`]).
    pub drop_probability: f64,
    pub bursts: Vec<Burst>,
    pub stalls: Vec<Stall>,
    pub kill: Option<Kill>,
}

/// What happens to the INS samples of an [`InsFault`] window.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum InsFaultKind {
    /// No sample reaches the estimator.
    Dropout,
    /// One float field per sample is NaN, the fields in turn.
    Nan,
    /// Every field of the sample (header and flags included) is random bits.
    Garbage,
    /// The position is offset by `offset_m` [m] along x and y each.
    Jump { offset_m: f64 },
    /// The sample carries the stamp `back_ms` [ms] before the newest stamp delivered before
    /// the window (a replayed old sample).
    OutOfOrder { back_ms: f64 },
}

impl InsFaultKind {
    /// A short name for tables.
    pub fn label(&self) -> &'static str {
        match self {
            Self::Dropout => "dropout",
            Self::Nan => "NaN fields",
            Self::Garbage => "garbage",
            Self::Jump { .. } => "position jump",
            Self::OutOfOrder { .. } => "out-of-order",
        }
    }
}

/// A window of faulty INS samples.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct InsFault {
    pub kind: InsFaultKind,
    pub at: At,
    /// Length [s].
    pub duration_s: f64,
}

/// Every fault of a run. The default is no fault at all (the runner's normal path).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FaultPlan {
    /// Seed of the random drops and of the garbage.
    pub seed: u64,
    pub controller: ControllerFaults,
    pub estimator: Vec<InsFault>,
}

/// A bad fault specification: which field, and what is wrong.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("fault plan: {what}: {problem}")]
pub struct FaultError {
    pub what: String,
    pub problem: String,
}

impl FaultError {
    fn new(what: impl Into<String>, problem: impl Into<String>) -> Self {
        Self {
            what: what.into(),
            problem: problem.into(),
        }
    }
}

fn non_negative(what: &str, field: &str, v: f64) -> Result<(), FaultError> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err(FaultError::new(
            format!("{what}.{field}"),
            format!("must be finite and >= 0, got {v}"),
        ))
    }
}

impl FaultPlan {
    /// No faults.
    pub fn none() -> Self {
        Self::default()
    }

    /// Whether any fault is configured.
    pub fn is_empty(&self) -> bool {
        let c = &self.controller;
        c.drop_every == 0
            && c.drop_probability == 0.0
            && c.bursts.is_empty()
            && c.stalls.is_empty()
            && c.kill.is_none()
            && self.estimator.is_empty()
    }

    /// Parse and validate a TOML fault plan.
    ///
    /// # Errors
    ///
    /// The TOML error, or the first bad field ([`FaultPlan::validate`]).
    pub fn from_toml(text: &str) -> Result<Self, FaultError> {
        let plan: Self =
            toml::from_str(text).map_err(|e| FaultError::new("toml", e.to_string()))?;
        plan.validate()?;
        Ok(plan)
    }

    /// Checks every field: probabilities in `[0, 1]`, times, lengths and delays finite and
    /// non-negative, every window with a start.
    ///
    /// # Errors
    ///
    /// The first bad field.
    pub fn validate(&self) -> Result<(), FaultError> {
        let c = &self.controller;
        let p = c.drop_probability;
        if !(p.is_finite() && (0.0..=1.0).contains(&p)) {
            return Err(FaultError::new(
                "controller.drop_probability",
                format!("must be in [0, 1], got {p}"),
            ));
        }
        for b in &c.bursts {
            b.at.validate("controller.bursts.at")?;
            non_negative("controller.bursts", "duration_s", b.duration_s)?;
        }
        for s in &c.stalls {
            s.at.validate("controller.stalls.at")?;
            non_negative("controller.stalls", "delay_ms", s.delay_ms)?;
        }
        if let Some(k) = &c.kill {
            k.at.validate("controller.kill.at")?;
            if let Some(r) = k.restart_after_s {
                non_negative("controller.kill", "restart_after_s", r)?;
            }
        }
        for f in &self.estimator {
            f.at.validate("estimator.at")?;
            non_negative("estimator", "duration_s", f.duration_s)?;
            match f.kind {
                InsFaultKind::Jump { offset_m } if !offset_m.is_finite() => {
                    return Err(FaultError::new(
                        "estimator.kind.jump.offset_m",
                        format!("must be finite, got {offset_m}"),
                    ));
                }
                InsFaultKind::OutOfOrder { back_ms } => {
                    non_negative("estimator.kind.out_of_order", "back_ms", back_ms)?;
                }
                _ => {}
            }
        }
        Ok(())
    }
}

/// What a faulted run measured (times in s of simulated time).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct FaultReport {
    /// When the first fault began (random and periodic drops begin at 0).
    pub fault_start_s: Option<f64>,
    /// When the last fault window ended; `None` if a fault never ended (random drops, a kill
    /// without restart) or none began.
    pub fault_end_s: Option<f64>,
    /// From the fault's start to the actuator's first `Fallback` step after it [s].
    pub time_to_fallback_s: Option<f64>,
    /// From the fault's end to the first `Tracking` step at or after it [s] (0 if the actuator
    /// never left `Tracking`).
    pub time_to_recover_s: Option<f64>,
    /// Whether the actuator was ever `Stale` or `Fallback` after the fault began.
    pub went_stale: bool,
    pub went_fallback: bool,
    /// Controller ticks lost to drops, bursts and the kill.
    pub ticks_dropped: u64,
    /// Ticks skipped while a stalled tick was still computing.
    pub ticks_busy: u64,
    /// Cold restarts of the controller.
    pub restarts: u32,
    /// INS samples withheld, and altered.
    pub ins_dropped: u64,
    pub ins_corrupted: u64,
    /// Samples the estimator rejected (any reason).
    pub states_rejected: u64,
    /// Altered samples the estimator accepted.
    pub corrupted_accepted: u64,
    /// Ticks that planned from a state made of altered data or not flagged `Valid` (must be 0).
    pub plans_from_invalid: u64,
    /// Ticks the planner itself held for an implausible state (`HeldInvalidState`).
    pub planner_held_invalid: u64,
    /// Speed at the end of the run [m/s].
    pub final_speed_mps: f64,
}

/// What the injector decided for an INS sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum InsFate {
    /// Delivered unchanged.
    Clean,
    /// Delivered altered.
    Corrupted,
    /// Withheld.
    Dropped,
}

/// What the injector decided for a controller tick.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum TickFate {
    /// Tick normally, its plan `extra_ns` late.
    Run { extra_ns: u64 },
    /// Tick after a cold restart (reset, prime, then tick).
    Restart,
    /// No tick.
    Drop,
    /// No tick: a stalled tick still computes.
    Busy,
}

/// A window start, resolved while the run goes.
#[derive(Clone, Copy, Debug)]
struct Trigger {
    at: At,
    fired_ns: Option<u64>,
}

impl Trigger {
    fn new(at: At) -> Self {
        Self { at, fired_ns: None }
    }

    fn update(&mut self, now_ns: u64, prev_s: f64, s: f64, lap_m: f64) {
        if self.fired_ns.is_some() {
            return;
        }
        let t_ok = self.at.t_s.is_none_or(|t| now_ns >= secs_to_ns(t));
        let s_ok = self.at.s_m.is_none_or(|s_m| {
            let s_m = s_m.rem_euclid(lap_m);
            ((s - s_m) / lap_m).floor() > ((prev_s - s_m) / lap_m).floor()
        });
        if t_ok && s_ok {
            self.fired_ns = Some(now_ns);
        }
    }

    /// Whether `now_ns` lies in `[start, start + len_ns)`.
    fn covers(&self, now_ns: u64, len_ns: u64) -> bool {
        self.fired_ns
            .is_some_and(|t0| now_ns >= t0 && now_ns < t0.saturating_add(len_ns))
    }
}

fn secs_to_ns(s: f64) -> u64 {
    (s * 1e9).round() as u64
}

/// SplitMix64: a small seeded generator for the drops and the garbage.
#[derive(Clone, Copy, Debug)]
struct SplitMix(u64);

impl SplitMix {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in `[0, 1)`.
    fn unit(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
    }
}

/// The runner's side of a [`FaultPlan`]: resolves windows, decides each sample's and tick's
/// fate and keeps the [`FaultReport`]. Allocates only in [`Injector::new`].
#[derive(Clone, Debug)]
pub(crate) struct Injector {
    active: bool,
    lap_m: f64,
    controller: ControllerFaults,
    bursts: Vec<Trigger>,
    stalls: Vec<Trigger>,
    kill: Option<Trigger>,
    ins: Vec<(InsFault, Trigger)>,
    rng: SplitMix,
    prev_s: f64,
    tick_count: u64,
    busy_until_ns: u64,
    killed: bool,
    nan_field: u32,
    /// Newest stamp delivered unaltered, and the newest before each window began.
    last_clean_stamp_ns: u64,
    replay_base_ns: Vec<Option<u64>>,
    pub(crate) report: FaultReport,
}

impl Injector {
    /// The injector of `plan` for a lap of `lap_m` [m].
    ///
    /// # Errors
    ///
    /// A bad plan ([`FaultPlan::validate`]).
    pub(crate) fn new(plan: &FaultPlan, lap_m: f64) -> Result<Self, FaultError> {
        plan.validate()?;
        let c = &plan.controller;
        let mut report = FaultReport::default();
        if c.drop_every > 0 || c.drop_probability > 0.0 {
            report.fault_start_s = Some(0.0);
        }
        Ok(Self {
            active: !plan.is_empty(),
            lap_m,
            controller: c.clone(),
            bursts: c.bursts.iter().map(|b| Trigger::new(b.at)).collect(),
            stalls: c.stalls.iter().map(|s| Trigger::new(s.at)).collect(),
            kill: c.kill.map(|k| Trigger::new(k.at)),
            ins: plan
                .estimator
                .iter()
                .map(|f| (*f, Trigger::new(f.at)))
                .collect(),
            rng: SplitMix(plan.seed ^ 0x5EED_FA17),
            prev_s: f64::NAN,
            tick_count: 0,
            busy_until_ns: 0,
            killed: false,
            nan_field: 0,
            last_clean_stamp_ns: 0,
            replay_base_ns: vec![None; plan.estimator.len()],
            report,
        })
    }

    /// Whether any fault is configured (else the runner takes its normal path).
    pub(crate) fn is_active(&self) -> bool {
        self.active
    }

    /// Resolve window starts at `now_ns` with the car at unwrapped centerline `s` [m].
    pub(crate) fn observe(&mut self, now_ns: u64, s: f64) {
        let prev = if self.prev_s.is_finite() {
            self.prev_s
        } else {
            s
        };
        self.prev_s = s;
        let lap = self.lap_m;
        let triggers = self
            .bursts
            .iter_mut()
            .chain(self.stalls.iter_mut())
            .chain(self.kill.iter_mut())
            .chain(self.ins.iter_mut().map(|(_, t)| t));
        for t in triggers {
            let was = t.fired_ns.is_some();
            t.update(now_ns, prev, s, lap);
            if !was && let Some(t0) = t.fired_ns {
                let t0 = t0 as f64 * 1e-9;
                self.report.fault_start_s =
                    Some(self.report.fault_start_s.map_or(t0, |f| f.min(t0)));
            }
        }
    }

    /// The fate of the INS `sample` at `now_ns`, altering it in place if corrupted.
    pub(crate) fn ins(&mut self, now_ns: u64, sample: &mut InsSample) -> InsFate {
        let mut fate = InsFate::Clean;
        for (i, (f, t)) in self.ins.iter().enumerate() {
            if !t.covers(now_ns, secs_to_ns(f.duration_s)) {
                continue;
            }
            match f.kind {
                InsFaultKind::Dropout => {
                    self.report.ins_dropped += 1;
                    return InsFate::Dropped;
                }
                InsFaultKind::Nan => {
                    let field = match self.nan_field % 8 {
                        0 => &mut sample.x_m,
                        1 => &mut sample.y_m,
                        2 => &mut sample.heading_rad,
                        3 => &mut sample.vx_mps,
                        4 => &mut sample.vy_mps,
                        5 => &mut sample.yaw_rate_radps,
                        6 => &mut sample.omega_r_radps,
                        _ => &mut sample.d_fz_n,
                    };
                    *field = f64::NAN;
                    self.nan_field += 1;
                }
                InsFaultKind::Garbage => {
                    let r = &mut self.rng;
                    sample.header.seq = r.next_u64();
                    sample.header.stamp_ns = r.next_u64();
                    sample.header.source = r.next_u64() as u8;
                    for v in [
                        &mut sample.x_m,
                        &mut sample.y_m,
                        &mut sample.heading_rad,
                        &mut sample.vx_mps,
                        &mut sample.vy_mps,
                        &mut sample.yaw_rate_radps,
                        &mut sample.omega_r_radps,
                        &mut sample.d_fz_n,
                    ] {
                        *v = f64::from_bits(r.next_u64());
                    }
                    sample.valid.bits = r.next_u64() as u32;
                }
                InsFaultKind::Jump { offset_m } => {
                    sample.x_m += offset_m;
                    sample.y_m += offset_m;
                }
                InsFaultKind::OutOfOrder { back_ms } => {
                    let base = *self.replay_base_ns[i].get_or_insert(self.last_clean_stamp_ns);
                    sample.header.stamp_ns = base.saturating_sub(secs_to_ns(back_ms * 1e-3));
                }
            }
            fate = InsFate::Corrupted;
        }
        match fate {
            InsFate::Corrupted => self.report.ins_corrupted += 1,
            _ => self.last_clean_stamp_ns = sample.header.stamp_ns,
        }
        fate
    }

    /// The fate of the controller tick due at `now_ns`.
    pub(crate) fn tick(&mut self, now_ns: u64) -> TickFate {
        if now_ns < self.busy_until_ns {
            self.report.ticks_busy += 1;
            return TickFate::Busy;
        }
        if let (Some(kill), Some(t)) = (&self.controller.kill, &self.kill)
            && let Some(t0) = t.fired_ns
            && now_ns >= t0
        {
            let back = kill
                .restart_after_s
                .map(|r| t0.saturating_add(secs_to_ns(r)));
            if back.is_none_or(|b| now_ns < b) {
                self.killed = true;
                self.report.ticks_dropped += 1;
                return TickFate::Drop;
            }
            if self.killed {
                self.killed = false;
                self.report.restarts += 1;
                self.tick_count += 1;
                return TickFate::Restart;
            }
        }
        self.tick_count += 1;
        let c = &self.controller;
        let periodic = c.drop_every > 0 && self.tick_count.is_multiple_of(c.drop_every as u64);
        let random = c.drop_probability > 0.0 && self.rng.unit() < c.drop_probability;
        let burst = self
            .bursts
            .iter()
            .zip(&c.bursts)
            .any(|(t, b)| t.covers(now_ns, secs_to_ns(b.duration_s)));
        if periodic || random || burst {
            self.report.ticks_dropped += 1;
            return TickFate::Drop;
        }
        for (t, s) in self.stalls.iter_mut().zip(&c.stalls) {
            if t.fired_ns.is_some_and(|t0| now_ns >= t0) {
                // Each stall delays one tick: the first due once its window starts.
                t.fired_ns = Some(u64::MAX);
                let extra = secs_to_ns(s.delay_ms * 1e-3);
                self.busy_until_ns = now_ns.saturating_add(extra);
                return TickFate::Run { extra_ns: extra };
            }
        }
        TickFate::Run { extra_ns: 0 }
    }

    /// When the last fault window ends [s], or `None` if one never ends or none began.
    pub(crate) fn fault_end_s(&self) -> Option<f64> {
        let c = &self.controller;
        if c.drop_every > 0 || c.drop_probability > 0.0 {
            return None;
        }
        let mut end: Option<u64> = None;
        let mut push = |t: &Trigger, len_ns: Option<u64>| -> bool {
            match (t.fired_ns, len_ns) {
                (Some(t0), Some(len)) => {
                    end = Some(end.map_or(t0 + len, |e| e.max(t0 + len)));
                    true
                }
                (Some(_), None) => false,
                (None, _) => true,
            }
        };
        for (t, b) in self.bursts.iter().zip(&c.bursts) {
            push(t, Some(secs_to_ns(b.duration_s)));
        }
        for (f, t) in &self.ins {
            push(t, Some(secs_to_ns(f.duration_s)));
        }
        if let (Some(k), Some(t)) = (&c.kill, &self.kill)
            && !push(t, k.restart_after_s.map(secs_to_ns))
        {
            return None;
        }
        // A stall's window is its tick's lateness; `busy_until_ns` is the last one's end.
        if self.stalls.iter().any(|t| t.fired_ns == Some(u64::MAX)) {
            end = Some(end.map_or(self.busy_until_ns, |e| e.max(self.busy_until_ns)));
        }
        end.map(|e| e as f64 * 1e-9)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_specs_are_clear_errors() {
        let mut p = FaultPlan::none();
        p.controller.drop_probability = 1.5;
        let e = p.validate().unwrap_err();
        assert_eq!(e.what, "controller.drop_probability");
        p.controller.drop_probability = f64::NAN;
        assert!(p.validate().is_err());
        p.controller.drop_probability = 0.3;
        p.controller.bursts.push(Burst {
            at: At::time(1.0),
            duration_s: -0.3,
        });
        assert_eq!(
            p.validate().unwrap_err().what,
            "controller.bursts.duration_s"
        );
        p.controller.bursts[0].duration_s = 0.3;
        p.controller.bursts[0].at = At::default();
        assert!(p.validate().unwrap_err().problem.contains("t_s"));
        let e = FaultPlan::from_toml("[controller]\ndrop_probabilty = 0.3\n").unwrap_err();
        assert_eq!(e.what, "toml");
    }

    #[test]
    fn toml_round_trips() {
        let text = r#"
            seed = 7
            [controller]
            drop_probability = 0.3
            bursts = [{ at = { s_m = 427.0 }, duration_s = 0.3 }]
            kill = { at = { t_s = 12.0 }, restart_after_s = 1.0 }
            [[estimator]]
            kind = "nan"
            at = { t_s = 5.0 }
            duration_s = 0.5
            [[estimator]]
            kind = { jump = { offset_m = 5.0 } }
            at = { t_s = 6.0 }
            duration_s = 0.1
        "#;
        let p = FaultPlan::from_toml(text).unwrap();
        assert_eq!(p.seed, 7);
        assert_eq!(p.controller.bursts[0].at.s_m, Some(427.0));
        assert_eq!(p.estimator[1].kind, InsFaultKind::Jump { offset_m: 5.0 });
        let back = FaultPlan::from_toml(&toml::to_string(&p).unwrap()).unwrap();
        assert_eq!(back, p);
    }

    #[test]
    fn the_example_in_the_docs_parses() {
        let doc = include_str!("../../docs/faults.md");
        let start = doc.find("```toml\n").expect("a TOML block") + 8;
        let len = doc[start..].find("```").expect("its end");
        let p = FaultPlan::from_toml(&doc[start..start + len]).unwrap();
        assert_eq!(p.controller.drop_every, 3);
        assert_eq!(p.estimator[0].kind, InsFaultKind::Nan);
        assert_eq!(p.controller.kill.and_then(|k| k.restart_after_s), Some(1.0));
    }

    #[test]
    fn random_drops_hit_the_rate_and_position_triggers_fire_on_crossing() {
        let mut p = FaultPlan::none();
        p.controller.drop_probability = 0.3;
        let mut inj = Injector::new(&p, 600.0).unwrap();
        let dropped = (0..10_000)
            .filter(|&k| inj.tick(k * 10_000_000) == TickFate::Drop)
            .count();
        assert!((2_800..3_200).contains(&dropped), "{dropped}");

        let mut p = FaultPlan::none();
        p.controller.bursts.push(Burst {
            at: At {
                t_s: None,
                s_m: Some(10.0),
            },
            duration_s: 0.3,
        });
        let mut inj = Injector::new(&p, 600.0).unwrap();
        inj.observe(0, 595.0);
        inj.observe(1_000_000, 599.0);
        assert_eq!(inj.report.fault_start_s, None);
        inj.observe(2_000_000, 611.0); // 11 m into the next lap
        assert_eq!(inj.report.fault_start_s, Some(0.002));
        assert_eq!(inj.tick(2_000_000), TickFate::Drop);
        assert_eq!(inj.tick(302_000_000), TickFate::Run { extra_ns: 0 });
        assert!(inj.fault_end_s().is_some_and(|e| (e - 0.302).abs() < 1e-9));
    }
}
