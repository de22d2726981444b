//! The plan the controller publishes after each RTI tick.

use iceoryx2::prelude::ZeroCopySend;

use crate::wire_enum::wire_enum;
use crate::{Header, Message, MessageError, ServiceKind, check_finite, check_reserved};

/// Largest horizon, in intervals, that a [`Plan`] can carry: the controller's `N` must not
/// exceed it. 64 intervals on the s-grid cover, e.g., 64 × 2.5 m = 160 m of track. A plan
/// holds `N + 1` nodes, at most [`N_NODES_MAX`]. Raising it changes the layout of [`Plan`]
/// (bump [`PROTOCOL_VERSION`](crate::PROTOCOL_VERSION)).
pub const N_MAX: usize = 64;

/// Node capacity of a [`Plan`]: `N_MAX + 1`.
pub const N_NODES_MAX: usize = N_MAX + 1;

/// Number of controls per node: `(delta, tau_comb_r, tau_brake_f)`, see [`control_index`].
pub const CONTROL_DIM: usize = 3;

/// Number of predicted states per node, see [`state_index`].
pub const STATE_DIM: usize = 8;

/// Indices into a row of [`Plan::controls`] (the model's control vector in path progress).
pub mod control_index {
    /// Steering angle `delta` (rad).
    pub const DELTA_RAD: usize = 0;
    /// Combined rear torque `tau_comb_r` (N m at the wheels): engine if `> 0`, rear brake if
    /// `< 0`.
    pub const TAU_COMB_R_NM: usize = 1;
    /// Front brake torque `tau_brake_f` (N m at the wheels, `<= 0`).
    pub const TAU_BRAKE_F_NM: usize = 2;
}

/// Bits of [`Plan::flags`].
pub mod plan_flags {
    /// Track the plan with its feedback law `u = ū(s) − K(s) (x − x̄(s))` between plans: the
    /// risk-averse MPC plans its particles under that law (paper eq. 7), so the car should
    /// run it too. Without the bit, the actuator applies the plan's controls alone.
    pub const FEEDBACK: u8 = 1;
    /// Every bit defined; a plan with any other bit set is invalid.
    pub const KNOWN: u8 = FEEDBACK;
}

/// Indices into a row of [`Plan::states`]: the model's state in path progress
/// `(r, v, beta, omega_r, dFz, e, dphi, t)`. Node `k` sits at `s = s0_m + k * ds_m`; the 8th
/// entry is the predicted time at that node, relative to node 0 (so `states[0][T_S]` is 0).
pub mod state_index {
    /// Yaw rate `r` (rad/s).
    pub const R_RADPS: usize = 0;
    /// Speed `v` (m/s).
    pub const V_MPS: usize = 1;
    /// Sideslip `beta` (rad).
    pub const BETA_RAD: usize = 2;
    /// Rear wheel speed `omega_r` (rad/s).
    pub const OMEGA_R_RADPS: usize = 3;
    /// Load transfer `dFz` (N).
    pub const D_FZ_N: usize = 4;
    /// Lateral offset `e` (m).
    pub const E_M: usize = 5;
    /// Heading error `dphi` (rad).
    pub const DPHI_RAD: usize = 6;
    /// Time `t` at the node, from node 0 (s).
    pub const T_S: usize = 7;
}

wire_enum! {
    /// Outcome of the controller tick that produced a [`Plan`]. An outcome, not an error: every
    /// status comes with a usable trajectory.
    ///
    /// "Fresh" plans ([`Converged`](Self::Converged), [`IterationLimit`](Self::IterationLimit))
    /// were computed in this tick from the state `state_seq`. The others carry the previous
    /// trajectory, and `state_seq` / `ins_stamp_ns` still name the state *that* trajectory was
    /// computed from, so a consumer that ages plans by `ins_stamp_ns` ages these correctly.
    /// A controller that has no trajectory yet (before its first fresh plan) publishes none.
    pub enum PlanStatus {
        /// The SQP iterations met their tolerances. Fresh.
        Converged = 0,
        /// The iteration budget was used up before convergence. With real-time iteration
        /// (one SQP iteration per tick) this is the normal status. Fresh.
        IterationLimit = 1,
        /// The QP backend failed numerically (factorisation, step length, its own iteration
        /// limit) or ran out of the controller's tick budget. The previous trajectory, shifted
        /// to the current `s0_m`.
        QpFailed = 2,
        /// The input state was rejected or failed validation. The previous trajectory, kept
        /// unchanged (not shifted: there is no trustworthy `s` to shift to).
        InvalidState = 3,
        /// The controller chose not to re-solve this tick (e.g. no new state yet). The previous
        /// trajectory, shifted to the current `s0_m`.
        Held = 4,
        /// The QP was reported (primal) infeasible: bounds and dynamics cannot all be met. The
        /// previous trajectory, shifted to the current `s0_m`.
        Infeasible = 5,
    }
}

impl PlanStatus {
    /// Whether the trajectory was computed in this tick (see the type's docs).
    #[inline]
    pub const fn is_fresh(self) -> bool {
        matches!(self, Self::Converged | Self::IterationLimit)
    }
}

/// A horizon of controls and predicted nominal states on the s-grid (5816 bytes, align 8),
/// published on the `plan` service after each controller tick.
///
/// Node `k < n_nodes` sits at `s = s0_m + k * ds_m`. Rows `n_nodes..N_NODES_MAX` of the arrays
/// are unused (write zeros; they are not validated). Read the used rows with
/// [`Plan::used_controls`] / [`Plan::used_states`], which never panic on a bad `n_nodes`.
#[derive(Debug, Clone, Copy, PartialEq, ZeroCopySend)]
#[type_name("ramp::v1::Plan")]
#[repr(C)]
pub struct Plan {
    /// Common header.
    pub header: Header,
    /// `header.seq` of the [`VehicleState`](crate::VehicleState) the trajectory was computed
    /// from (see [`PlanStatus`] for plans that were kept or shifted).
    pub state_seq: u64,
    /// `ins_stamp_ns` of that state: the age reference of this plan.
    pub ins_stamp_ns: u64,
    /// Arc length of node 0 (m).
    pub s0_m: f64,
    /// Spacing of the s-grid (m, `> 0`).
    pub ds_m: f64,
    /// Wall time of the whole tick, from receiving the state to publishing (ns).
    pub solve_ns: u64,
    /// Wall time of the RTI preparation phase (linearisation, condensing) (ns).
    pub prepare_ns: u64,
    /// Wall time of the RTI feedback phase (the QP solve once the state is known) (ns).
    pub feedback_ns: u64,
    /// Number of nodes in use, `N + 1`, in `2..=N_NODES_MAX`.
    pub n_nodes: u32,
    /// Completed laps at `s0_m` (0 if the controller does not count laps).
    pub lap: u32,
    /// Iterations the QP backend used in this tick (0 if it did not run).
    pub qp_iterations: u32,
    /// Raw [`PlanStatus`]; read it with [`Plan::status`].
    pub status: u8,
    /// How to track the plan: a set of [`plan_flags`] bits.
    pub flags: u8,
    /// Explicit padding; zero.
    pub reserved: [u8; 2],
    /// Controls per node, see [`control_index`] for the column order.
    pub controls: [[f64; CONTROL_DIM]; N_NODES_MAX],
    /// Predicted nominal states per node, see [`state_index`] for the column order.
    pub states: [[f64; STATE_DIM]; N_NODES_MAX],
}

impl Default for Plan {
    /// All zeros (`n_nodes = 0`, header unset): a blank to fill in, not a valid plan.
    fn default() -> Self {
        Self {
            header: Header::default(),
            state_seq: 0,
            ins_stamp_ns: 0,
            s0_m: 0.0,
            ds_m: 0.0,
            solve_ns: 0,
            prepare_ns: 0,
            feedback_ns: 0,
            n_nodes: 0,
            lap: 0,
            qp_iterations: 0,
            status: 0,
            flags: 0,
            reserved: [0; 2],
            controls: [[0.0; CONTROL_DIM]; N_NODES_MAX],
            states: [[0.0; STATE_DIM]; N_NODES_MAX],
        }
    }
}

impl Plan {
    /// The status of the tick that produced this plan.
    ///
    /// # Errors
    ///
    /// [`MessageError::InvalidDiscriminant`] if the byte is not a [`PlanStatus`].
    #[inline]
    pub fn status(&self) -> Result<PlanStatus, MessageError> {
        PlanStatus::try_from(self.status).map_err(|e| e.in_field("status"))
    }

    /// `n_nodes` clamped to the capacity [`N_NODES_MAX`].
    #[inline]
    pub fn nodes(&self) -> usize {
        (self.n_nodes as usize).min(N_NODES_MAX)
    }

    /// The rows of [`Plan::controls`] in use.
    #[inline]
    pub fn used_controls(&self) -> &[[f64; CONTROL_DIM]] {
        &self.controls[..self.nodes()]
    }

    /// The rows of [`Plan::states`] in use.
    #[inline]
    pub fn used_states(&self) -> &[[f64; STATE_DIM]] {
        &self.states[..self.nodes()]
    }

    /// Arc length of node `k` (m): `s0_m + k * ds_m`.
    #[inline]
    pub fn node_s_m(&self, k: usize) -> f64 {
        self.s0_m + k as f64 * self.ds_m
    }

    /// See [`Message::validate`]: header, `n_nodes` in `2..=N_NODES_MAX`, finite `s0_m`,
    /// finite `ds_m > 0`, a known status byte, known flag bits, zero reserved bytes, and in every used row
    /// finite controls and states with `tau_brake_f <= 0`.
    ///
    /// # Errors
    ///
    /// The first violation, as a [`MessageError`].
    pub fn validate(&self) -> Result<(), MessageError> {
        self.header.validate()?;
        if !(2..=N_NODES_MAX as u32).contains(&self.n_nodes) {
            return Err(MessageError::OutOfRange { field: "n_nodes" });
        }
        check_finite("s0_m", self.s0_m)?;
        check_finite("ds_m", self.ds_m)?;
        if self.ds_m <= 0.0 {
            return Err(MessageError::OutOfRange { field: "ds_m" });
        }
        self.status()?;
        if self.flags & !plan_flags::KNOWN != 0 {
            return Err(MessageError::OutOfRange { field: "flags" });
        }
        check_reserved("reserved", &self.reserved)?;
        for u in self.used_controls() {
            if !u.iter().all(|v| v.is_finite()) {
                return Err(MessageError::NonFinite { field: "controls" });
            }
            if u[control_index::TAU_BRAKE_F_NM] > 0.0 {
                return Err(MessageError::OutOfRange { field: "controls" });
            }
        }
        for x in self.used_states() {
            if !x.iter().all(|v| v.is_finite()) {
                return Err(MessageError::NonFinite { field: "states" });
            }
        }
        Ok(())
    }
}

impl Message for Plan {
    const SERVICE: ServiceKind = ServiceKind::Plan;

    fn header(&self) -> &Header {
        &self.header
    }

    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }

    fn validate(&self) -> Result<(), MessageError> {
        Plan::validate(self)
    }
}
