//! The estimator: one INS sample in, one path-relative [`VehicleState`] out.

use core::fmt;

use model::track::{Path, wrap_to_pi};
use shared_types::rt::Task;
use shared_types::{
    Header, InsSample, InsValid, MessageError, RejectReason, Source, StateValidity, VehicleState,
};

use crate::settings::{EstimatorSettings, LoadTransferSource, SettingsError};

/// The groups an accepted sample must vouch for: pose, body velocity, yaw rate, wheel speed.
/// Load transfer is optional (see [`LoadTransferSource`]).
pub const REQUIRED_GROUPS: InsValid = InsValid {
    bits: InsValid::POSE.bits
        | InsValid::VELOCITY.bits
        | InsValid::YAW_RATE.bits
        | InsValid::WHEEL_SPEED.bits,
};

/// Nanoseconds per second.
const NS_PER_S: f64 = 1e9;

/// Smallest `1 − κ e` used when predicting `s` for the lap unwrap (beyond the centre of
/// curvature the progress rate is undefined; the prediction only has to pick the right lap).
const MIN_METRIC: f64 = 0.1;

/// A quantity of an INS sample (or derived from it) that a plausibility check refused.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Quantity {
    /// Position `(x, y)`.
    Position,
    /// Heading `ψ`.
    Heading,
    /// Speed `v = hypot(v_x, v_y)`.
    Speed,
    /// Sideslip `β = atan2(v_y, v_x)`.
    Sideslip,
    /// Yaw rate `r`.
    YawRate,
    /// Rear wheel speed `ω_r`.
    WheelSpeed,
    /// The sample's load transfer `ΔF_z` (an axle load would be negative).
    LoadTransfer,
    /// Lateral offset `e` from the reference path.
    LateralOffset,
}

/// Why [`Estimator::step`] rejected a sample (or [`Estimator::check_stale`] flagged the
/// state). `Copy + Eq`, no heap data; [`Reject::reason`] gives the wire code.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Reject {
    /// The sample failed [`InsSample::validate`] (a NaN or infinity, unknown flag bits, a bad
    /// header or reserved byte). Wire code [`RejectReason::NonFinite`].
    Invalid(MessageError),
    /// A group of [`REQUIRED_GROUPS`] is not vouched for; the value holds the missing bits.
    /// Wire code [`RejectReason::NonFinite`] (the data is not usable, like a NaN).
    Missing(InsValid),
    /// The stamp or the sequence number is not newer than the last accepted sample's.
    /// Wire code [`RejectReason::OutOfOrder`].
    OutOfOrder,
    /// A value is outside its plausible range ([`EstimatorSettings`]). Wire code
    /// [`RejectReason::NonFinite`]: `shared_types` has no code for "absurd but finite", and
    /// the consumer's reaction (do not use the sample) is the same.
    OutOfRange(Quantity),
    /// Position, speed or heading moved further than the car can since the last accepted
    /// sample. Wire code [`RejectReason::Jump`].
    Jump(Quantity),
    /// No sample was accepted within [`EstimatorSettings::stale_after_ns`] (from
    /// [`Estimator::check_stale`] only). Wire code [`RejectReason::Stale`].
    Stale,
}

impl Reject {
    /// The code this rejection travels as in [`VehicleState::validity`] (unless the state is
    /// stale, which takes precedence; see [`Estimator::step`]).
    #[inline]
    pub const fn reason(self) -> RejectReason {
        match self {
            Self::Invalid(_) | Self::Missing(_) | Self::OutOfRange(_) => RejectReason::NonFinite,
            Self::OutOfOrder => RejectReason::OutOfOrder,
            Self::Jump(_) => RejectReason::Jump,
            Self::Stale => RejectReason::Stale,
        }
    }

    /// A code for [`Health::last_error_code`](shared_types::Health::last_error_code): the
    /// variant's position plus one (0 means no error).
    #[inline]
    pub const fn code(self) -> u32 {
        match self {
            Self::Invalid(_) => 1,
            Self::Missing(_) => 2,
            Self::OutOfOrder => 3,
            Self::OutOfRange(_) => 4,
            Self::Jump(_) => 5,
            Self::Stale => 6,
        }
    }
}

impl fmt::Display for Reject {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Invalid(e) => write!(f, "Reject::Invalid: {e}"),
            Self::Missing(bits) => write!(f, "Reject::Missing: valid bits {:#x}", bits.bits),
            Self::OutOfOrder => write!(f, "Reject::OutOfOrder"),
            Self::OutOfRange(q) => write!(f, "Reject::OutOfRange: {q:?}"),
            Self::Jump(q) => write!(f, "Reject::Jump: {q:?}"),
            Self::Stale => write!(f, "Reject::Stale"),
        }
    }
}

impl core::error::Error for Reject {}

/// Counters since construction, for health reports (read outside the deadline).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct EstimatorStats {
    /// Samples accepted.
    pub accepted: u64,
    /// Samples rejected.
    pub rejected: u64,
    /// States published flagged [`RejectReason::Stale`] (by `step` or `check_stale`).
    pub stale: u64,
    /// The last rejection, if any.
    pub last_reject: Option<Reject>,
}

/// What the estimator remembers of the last accepted sample.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Accepted {
    stamp_ns: u64,
    seq: u64,
    x: f64,
    y: f64,
    heading: f64,
    vx: f64,
    vy: f64,
    r: f64,
    v: f64,
    /// `s` wrapped into `[0, L)`: the projection hint.
    s_wrapped: f64,
}

/// INS samples to path-relative vehicle states, with validation (DESIGN.md §5).
///
/// For every sample, [`Estimator::step`] writes a complete [`VehicleState`] to publish:
///
/// - **Accepted**: `validity = Valid`, `(r, v, β, ω_r, ΔF_z, e, Δφ, s)` from the sample with
///   `v = hypot(v_x, v_y)`, `β = atan2(v_y, v_x)`, and `(s, e, Δφ)` =
///   [`Path::frenet`]`(x, y, ψ + β, hint = previous s)` relative to the reference path; `s` is
///   **unwrapped** (it keeps growing over laps, see below). `ins_stamp_ns`/`ins_seq` name the
///   sample.
/// - **Rejected**: the numeric fields and `ins_stamp_ns`/`ins_seq` repeat the last accepted
///   state (zeros before the first), and `validity = Rejected(reason)`, where the reason is
///   [`RejectReason::Stale`] if the last accepted sample is more than
///   [`EstimatorSettings::stale_after_ns`] older than this sample, else [`Reject::reason`]
///   (also before the first accepted sample). A consumer that ages a state by `ins_stamp_ns`
///   thus ages a repeated state correctly.
///
/// Checks, in this order, each against the **last accepted** sample:
///
/// 1. [`InsSample::validate`] ([`Reject::Invalid`]) and the [`REQUIRED_GROUPS`] bits
///    ([`Reject::Missing`]);
/// 2. strictly newer `stamp_ns` **and** `seq` ([`Reject::OutOfOrder`]; a restarted INS whose
///    `seq` starts again needs [`Estimator::reset`]);
/// 3. plausible ranges ([`Reject::OutOfRange`]): speed, sideslip (only above
///    `sideslip_check_min_speed_mps`, clamped below), yaw rate, wheel speed, axle loads
///    `F_z,f = F_nom,zf − ΔF_z ≥ 0` and `F_z,r ≥ 0` when the INS value is used;
/// 4. jump envelopes over the elapsed `dt` ([`Reject::Jump`]): position within
///    `(v_last + a_max dt) dt + margin`, speed within `a_max dt + margin`, heading within
///    `r_max dt + margin`. Because the envelopes grow with `dt`, a genuine relocalisation of
///    the INS by `d` metres is accepted after about `sqrt(d / a_max)` seconds of rejections
///    (0.5 s for 5 m), flagged `Stale` after `stale_after_ns`;
/// 5. `|e|` within `max_lateral_offset_m` of the reference path ([`Reject::OutOfRange`]).
///
/// **Lap unwrap.** The projection returns `s ∈ [0, L)`; the published `s` is
/// `s_pred + s_diff(s_wrapped, s_pred)` with `s_pred = s_last + v cos Δφ / (1 − κ e) dt`
/// predicted from the last accepted state, so it is continuous across the lap wrap and stays
/// on the right lap through gaps in the samples as long as the prediction is within half a lap.
/// The first sample (and the first after [`Estimator::reset`]) continues from the last
/// published `s` by the shortest difference, or starts at `s_wrapped` (lap 0).
///
/// **Load transfer.** See [`LoadTransferSource`]; the estimate starts at 0 N on the first
/// sample and is updated by the exact discretisation of the first-order lag,
/// `ΔF_z ← ΔF_z + (1 − e^{−c dt}) (m a_x h_cg / (a + b) − ΔF_z)`.
///
/// **Header.** `seq` counts the states written (1, 2, …, rejected ones included), `source` is
/// [`Source::Estimator`], `stamp_ns` is the sample's stamp (never decreasing): the process
/// overwrites it with the publish time ([`Message::header_mut`](shared_types::Message)) just
/// before sending; the lock-step simulator keeps it.
///
/// Nothing here allocates after [`Estimator::new`] (pinned by `tests/no_alloc.rs`). The time
/// base is the samples' own stamps; a sample stamped far in the future is the process's to
/// refuse (it knows the clock).
#[derive(Debug, Clone)]
pub struct Estimator {
    path: Path,
    settings: EstimatorSettings,
    /// The last accepted sample, `None` before the first and after [`Estimator::reset`].
    last: Option<Accepted>,
    /// The last accepted state (the numeric fields, `ins_stamp_ns`, `ins_seq`).
    good: VehicleState,
    /// Whether `good` holds an accepted state (survives [`Estimator::reset`]).
    has_good: bool,
    /// Sequence number of the last state written.
    seq: u64,
    /// Stamp of the last state written.
    out_stamp_ns: u64,
    stats: EstimatorStats,
}

impl Estimator {
    /// An estimator of states relative to `path` (the reference racing line: the MPC's
    /// `(s, e, Δφ)` are relative to it).
    ///
    /// # Errors
    ///
    /// The first bad setting ([`EstimatorSettings::validate`]).
    pub fn new(path: Path, settings: EstimatorSettings) -> Result<Self, SettingsError> {
        settings.validate()?;
        Ok(Self {
            path,
            settings,
            last: None,
            good: VehicleState::default(),
            has_good: false,
            seq: 0,
            out_stamp_ns: 0,
            stats: EstimatorStats::default(),
        })
    }

    /// The reference path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The settings.
    pub fn settings(&self) -> &EstimatorSettings {
        &self.settings
    }

    /// Counters since construction.
    pub fn stats(&self) -> &EstimatorStats {
        &self.stats
    }

    /// The last accepted state, if any (`validity` Valid).
    pub fn last_good(&self) -> Option<&VehicleState> {
        self.has_good.then_some(&self.good)
    }

    /// Completed laps of the last accepted `s`: `⌊s / L⌋` (0 before the first sample).
    pub fn lap(&self) -> i64 {
        (self.good.s_m / self.path.length()).floor() as i64
    }

    /// Forgets the last accepted sample, so that the next one is accepted without the order
    /// and jump checks (for an INS that restarted, e.g. with its `seq` back at 1). The lap
    /// count continues from the last published `s`; staleness still counts from the last
    /// accepted sample.
    pub fn reset(&mut self) {
        self.last = None;
    }

    /// Converts and checks one sample; writes the state to publish into `out` in every case
    /// (see the type's docs for what it holds).
    ///
    /// # Errors
    ///
    /// Why the sample was rejected; `out` is still complete and meant to be published.
    pub fn step(&mut self, ins: &InsSample, out: &mut VehicleState) -> Result<(), Reject> {
        match self.accept(ins) {
            Ok(()) => {
                self.stats.accepted += 1;
                self.write(out, ins.header.stamp_ns, StateValidity::Valid);
                Ok(())
            }
            Err(reject) => {
                self.stats.rejected += 1;
                self.stats.last_reject = Some(reject);
                let stale = self.has_good
                    && ins.header.stamp_ns.saturating_sub(self.good.ins_stamp_ns)
                        > self.settings.stale_after_ns;
                let reason = if stale {
                    self.stats.stale += 1;
                    RejectReason::Stale
                } else {
                    reject.reason()
                };
                self.write(out, ins.header.stamp_ns, StateValidity::Rejected(reason));
                Err(reject)
            }
        }
    }

    /// For a loop that woke up without a sample (e.g. a listener timeout): if no sample has
    /// been accepted within [`EstimatorSettings::stale_after_ns`] before `now_ns` (or none
    /// since construction), writes the last accepted state flagged
    /// [`RejectReason::Stale`] into `out`, stamped `now_ns`, and returns
    /// `Err(Reject::Stale)`: publish it. Otherwise leaves `out` alone and returns `Ok(())`.
    ///
    /// # Errors
    ///
    /// [`Reject::Stale`] as above.
    pub fn check_stale(&mut self, now_ns: u64, out: &mut VehicleState) -> Result<(), Reject> {
        let fresh = self.has_good
            && now_ns.saturating_sub(self.good.ins_stamp_ns) <= self.settings.stale_after_ns;
        if fresh {
            return Ok(());
        }
        self.stats.stale += 1;
        self.write(out, now_ns, StateValidity::Rejected(RejectReason::Stale));
        Err(Reject::Stale)
    }

    /// Writes `good` with a new header and `validity` into `out`.
    fn write(&mut self, out: &mut VehicleState, stamp_ns: u64, validity: StateValidity) {
        self.seq += 1;
        self.out_stamp_ns = self.out_stamp_ns.max(stamp_ns);
        *out = VehicleState {
            header: Header::new(Source::Estimator, self.seq, self.out_stamp_ns),
            validity: validity.as_u8(),
            reserved: [0; 7],
            ..self.good
        };
    }

    /// Checks `ins`; on success updates `last` and `good`.
    fn accept(&mut self, ins: &InsSample) -> Result<(), Reject> {
        let set = &self.settings;
        ins.validate().map_err(Reject::Invalid)?;
        if !ins.valid.contains(REQUIRED_GROUPS) {
            return Err(Reject::Missing(InsValid {
                bits: REQUIRED_GROUPS.bits & !ins.valid.bits,
            }));
        }
        let stamp_ns = ins.header.stamp_ns;
        if let Some(l) = &self.last
            && (stamp_ns <= l.stamp_ns || ins.header.seq <= l.seq)
        {
            return Err(Reject::OutOfOrder);
        }

        // Plausible ranges.
        let (vx, vy) = (ins.vx_mps, ins.vy_mps);
        let v = vx.hypot(vy);
        if v > set.max_speed_mps {
            return Err(Reject::OutOfRange(Quantity::Speed));
        }
        let mut beta = vy.atan2(vx);
        if v >= set.sideslip_check_min_speed_mps {
            if beta.abs() > set.max_sideslip_rad {
                return Err(Reject::OutOfRange(Quantity::Sideslip));
            }
        } else {
            beta = beta.clamp(-set.max_sideslip_rad, set.max_sideslip_rad);
        }
        let r = ins.yaw_rate_radps;
        if r.abs() > set.max_yaw_rate_radps {
            return Err(Reject::OutOfRange(Quantity::YawRate));
        }
        if ins.omega_r_radps.abs() > set.max_wheel_speed_radps {
            return Err(Reject::OutOfRange(Quantity::WheelSpeed));
        }
        let veh = &set.vehicle;
        let use_ins_dfz = set.load_transfer == LoadTransferSource::PreferIns
            && ins.valid.contains(InsValid::LOAD_TRANSFER);
        if use_ins_dfz && (ins.d_fz_n > veh.f_nom_zf() || -ins.d_fz_n > veh.f_nom_zr()) {
            return Err(Reject::OutOfRange(Quantity::LoadTransfer));
        }

        // Jump envelopes against the last accepted sample.
        let dt = self.last.map(|l| (stamp_ns - l.stamp_ns) as f64 / NS_PER_S);
        if let (Some(l), Some(dt)) = (&self.last, dt) {
            let reach = (l.v + set.max_accel_mps2 * dt) * dt + set.jump_margin_m;
            if (ins.x_m - l.x).hypot(ins.y_m - l.y) > reach {
                return Err(Reject::Jump(Quantity::Position));
            }
            if (v - l.v).abs() > set.max_accel_mps2 * dt + set.speed_jump_margin_mps {
                return Err(Reject::Jump(Quantity::Speed));
            }
            let turn = wrap_to_pi(ins.heading_rad - l.heading).abs();
            if turn > set.max_yaw_rate_radps * dt + set.heading_jump_margin_rad {
                return Err(Reject::Jump(Quantity::Heading));
            }
        }

        // Path coordinates relative to the reference path.
        let hint = self.last.map(|l| l.s_wrapped);
        let (s_wrapped, e, d_phi) =
            self.path
                .frenet(ins.x_m, ins.y_m, ins.heading_rad + beta, hint);
        if e.abs() > set.max_lateral_offset_m {
            return Err(Reject::OutOfRange(Quantity::LateralOffset));
        }

        // Everything checked: commit.
        let s = match (&self.last, dt) {
            (Some(_), Some(dt)) => {
                let g = &self.good;
                let metric = (1.0 - self.path.kappa(g.s_m) * g.e_m).max(MIN_METRIC);
                let s_pred = g.s_m + g.speed_mps * g.dphi_rad.cos() / metric * dt;
                s_pred + self.path.s_diff(s_wrapped, s_pred)
            }
            _ if self.has_good => self.good.s_m + self.path.s_diff(s_wrapped, self.good.s_m),
            _ => s_wrapped,
        };
        let d_fz = match set.load_transfer {
            LoadTransferSource::Zero => 0.0,
            _ if use_ins_dfz => ins.d_fz_n,
            _ => match (&self.last, dt) {
                (Some(l), Some(dt)) => {
                    // Body-frame longitudinal acceleration, midpoint rule for the r v_y term.
                    let a_x = (vx - l.vx) / dt - 0.5 * (r * vy + l.r * l.vy);
                    let target = veh.m * a_x * veh.h_cg / veh.wheelbase();
                    let gain = 1.0 - (-veh.c * dt).exp();
                    self.good.d_fz_n + gain * (target - self.good.d_fz_n)
                }
                _ => 0.0,
            },
        };
        self.good
            .set_from_array(&[r, v, beta, ins.omega_r_radps, d_fz, e, d_phi, s]);
        self.good.ins_stamp_ns = stamp_ns;
        self.good.ins_seq = ins.header.seq;
        self.has_good = true;
        self.last = Some(Accepted {
            stamp_ns,
            seq: ins.header.seq,
            x: ins.x_m,
            y: ins.y_m,
            heading: ins.heading_rad,
            vx,
            vy,
            r,
            v,
            s_wrapped,
        });
        Ok(())
    }
}

impl Task for Estimator {
    type In = InsSample;
    type Out = VehicleState;
    type Error = Reject;

    /// [`Estimator::step`]: `out` is complete (and to be published) also on error.
    fn step(&mut self, input: &InsSample, out: &mut VehicleState) -> Result<(), Reject> {
        Estimator::step(self, input, out)
    }
}
