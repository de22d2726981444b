//! The [`Injector`]: a [`FaultPlan`] applied while a run goes. It resolves the windows'
//! starts, decides each INS sample's ([`InsFate`]) and controller tick's ([`TickFate`]) fate
//! and keeps the [`FaultReport`]. The lock-step runner and the real-time processes drive the
//! same injector, each on its own clock.

use shared_types::InsSample;

use crate::plan::{At, ControllerFaults, FaultError, FaultPlan, InsFault, InsFaultKind};
use crate::report::FaultReport;

/// What the injector decided for an INS sample.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum InsFate {
    /// Delivered unchanged.
    Clean,
    /// Delivered altered.
    Corrupted,
    /// Withheld.
    Dropped,
}

/// What the injector decided for a controller tick.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum TickFate {
    /// Tick normally, its plan `extra_ns` \[ns\] late (a stall; 0 otherwise).
    Run {
        /// The stall's extra delay \[ns\].
        extra_ns: u64,
    },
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

/// A [`FaultPlan`] while a run goes: resolves windows, decides each sample's and tick's fate
/// and keeps the [`FaultReport`]. Allocates only in [`Injector::new`], so that a real-time
/// loop may call it.
///
/// Times are `now_ns` \[ns\] on the caller's clock, counted from the run's start (the lock-step
/// runner's simulated time; a process's time since its first input); positions are the
/// unwrapped centerline `s` \[m\].
#[derive(Clone, Debug)]
pub struct Injector {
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
    /// What the injector did so far (the runner also fills in the actuator's side).
    pub report: FaultReport,
}

/// One process's part of a fault plan file (`--faults FILE`), ready to inject: what the
/// `controller` and `estimator_bridge` binaries load at start-up.
#[derive(Debug)]
pub struct ProcessFaults {
    /// The plan file.
    pub path: std::path::PathBuf,
    /// The injector of the process's part.
    pub injector: Injector,
    /// What the part injects, for messages ("controller", "INS").
    what: &'static str,
}

impl ProcessFaults {
    /// The part `part` (e.g. [`FaultPlan::controller_part`]) of the plan in `path`, for a lap
    /// of `lap_m` \[m\]; `what` names its faults in messages.
    ///
    /// # Errors
    ///
    /// The file that cannot be read, or the file and its first bad field.
    pub fn load(
        path: &std::path::Path,
        part: fn(&FaultPlan) -> FaultPlan,
        lap_m: f64,
        what: &'static str,
    ) -> Result<Self, String> {
        let plan = FaultPlan::load(path).map_err(|e| e.to_string())?;
        let injector =
            Injector::new(&part(&plan), lap_m).map_err(|e| format!("{}: {e}", path.display()))?;
        Ok(Self {
            path: path.to_path_buf(),
            injector,
            what,
        })
    }

    /// `--check-config`'s line for process `name`: the plan is usable, and whether it holds
    /// faults for this process.
    pub fn checked_line(&self, name: &str) -> String {
        let none = if self.injector.is_active() { "" } else { "no " };
        format!(
            "{name}: fault plan {} is usable ({none}{} faults)",
            self.path.display(),
            self.what
        )
    }

    /// The injector, for process `name` to inject from now on; prints
    /// [`ProcessFaults::injecting_line`] to stderr when there is one.
    pub fn announced(self, name: &str) -> Injector {
        if let Some(line) = self.injecting_line(name) {
            eprintln!("{line}");
        }
        self.injector
    }

    /// The start-up line for process `name` when the plan holds faults for it.
    pub fn injecting_line(&self, name: &str) -> Option<String> {
        self.injector.is_active().then(|| {
            format!(
                "{name}: injecting the {} faults of {}",
                self.what,
                self.path.display()
            )
        })
    }
}

impl Injector {
    /// The injector of `plan` for a lap of `lap_m` \[m\].
    ///
    /// # Errors
    ///
    /// A bad plan ([`FaultPlan::validate`]) or a lap that is not positive.
    pub fn new(plan: &FaultPlan, lap_m: f64) -> Result<Self, FaultError> {
        plan.validate()?;
        if !(lap_m.is_finite() && lap_m > 0.0) {
            return Err(FaultError::new(
                "lap length",
                format!("must be finite and > 0 m, got {lap_m}"),
            ));
        }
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

    /// Whether any fault is configured (else the caller takes its normal path).
    pub fn is_active(&self) -> bool {
        self.active
    }

    /// Resolve window starts at `now_ns` with the car at unwrapped centerline `s` \[m\].
    pub fn observe(&mut self, now_ns: u64, s: f64) {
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
    pub fn ins(&mut self, now_ns: u64, sample: &mut InsSample) -> InsFate {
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
    pub fn tick(&mut self, now_ns: u64) -> TickFate {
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

    /// When the last fault window ends \[s\], or `None` if one never ends or none began.
    pub fn fault_end_s(&self) -> Option<f64> {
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
    use crate::plan::Burst;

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

    #[test]
    fn a_process_loads_its_part_of_a_plan_file_and_says_what_it_injects() {
        let dir = std::env::temp_dir().join(format!("ramp-process-faults-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("plan.toml");
        // controller faults only: the estimator's part of it is empty
        std::fs::write(&path, "[controller]\ndrop_every = 3\n").unwrap();

        let c =
            ProcessFaults::load(&path, FaultPlan::controller_part, 600.0, "controller").unwrap();
        assert!(c.injector.is_active());
        let shown = path.display().to_string();
        assert_eq!(
            c.checked_line("controller"),
            format!("controller: fault plan {shown} is usable (controller faults)")
        );
        assert_eq!(
            c.injecting_line("controller"),
            Some(format!(
                "controller: injecting the controller faults of {shown}"
            ))
        );
        let e = ProcessFaults::load(&path, FaultPlan::estimator_part, 600.0, "INS").unwrap();
        assert!(!e.injector.is_active());
        assert_eq!(
            e.checked_line("estimator_bridge"),
            format!("estimator_bridge: fault plan {shown} is usable (no INS faults)")
        );
        assert_eq!(e.injecting_line("estimator_bridge"), None);

        // a bad lap, a bad field and a missing file are errors that name the file
        let lap = ProcessFaults::load(&path, FaultPlan::controller_part, 0.0, "controller");
        assert!(lap.unwrap_err().contains(&shown));
        std::fs::write(&path, "[controller]\ndrop_probability = 2.0\n").unwrap();
        let bad = ProcessFaults::load(&path, FaultPlan::controller_part, 600.0, "controller");
        let msg = bad.unwrap_err();
        assert!(
            msg.contains(&shown) && msg.contains("drop_probability"),
            "{msg}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
        let gone = ProcessFaults::load(&path, FaultPlan::controller_part, 600.0, "controller");
        assert!(gone.unwrap_err().contains(&shown));
    }
}
