//! Actuator commands published by `actuator_bridge` at 1 kHz.

use iceoryx2::prelude::ZeroCopySend;

use crate::wire_enum::wire_enum;
use crate::{Header, Message, MessageError, ServiceKind, check_finite, check_reserved};

wire_enum! {
    /// How `actuator_bridge` produced an [`ActuatorCommand`].
    pub enum CommandMode {
        /// Interpolating a plan younger than the staleness limit.
        Tracking = 0,
        /// Still interpolating the newest plan, but it is older than the staleness limit.
        Stale = 1,
        /// The plan is too old (or unusable): the safe fallback with the last plan: no engine
        /// torque, steering that tracks the last plan, controlled braking.
        Fallback = 2,
        /// No plan received since start: the safe fallback with nothing to track (no engine
        /// torque, steering held, controlled braking).
        NoPlan = 3,
    }
}

/// One actuator command (96 bytes, align 8), published on the `command` service.
///
/// Torques are at the wheels. The rear torque is given both combined (`tau_comb_r_nm`, the
/// model's control) and split (`tau_engine_nm = max(0, tau_comb_r_nm)`, `tau_brake_r_nm =
/// min(0, tau_comb_r_nm)`, what an actuator applies); [`ActuatorCommand::set_tau_comb_r`]
/// writes all three and [`ActuatorCommand::validate`] checks that they agree.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("ramp::v1::ActuatorCommand")]
#[repr(C)]
pub struct ActuatorCommand {
    /// Common header; `stamp_ns` is when the command was computed.
    pub header: Header,
    /// Steering angle `delta` (rad).
    pub delta_rad: f64,
    /// Engine torque (N m, `>= 0`).
    pub tau_engine_nm: f64,
    /// Rear brake torque (N m, `<= 0`).
    pub tau_brake_r_nm: f64,
    /// Front brake torque (N m, `<= 0`).
    pub tau_brake_f_nm: f64,
    /// Combined rear torque (N m): `tau_engine_nm + tau_brake_r_nm`.
    pub tau_comb_r_nm: f64,
    /// Arc length at which the plan was interpolated (m; dead-reckoned between states).
    pub s_m: f64,
    /// `header.seq` of the plan interpolated (0 in [`CommandMode::NoPlan`]).
    pub plan_seq: u64,
    /// Age of that plan's state at `header.stamp_ns`: `stamp_ns - plan.ins_stamp_ns` (ns;
    /// `u64::MAX` in [`CommandMode::NoPlan`]).
    pub plan_age_ns: u64,
    /// Raw [`CommandMode`]; read it with [`ActuatorCommand::mode`].
    pub mode: u8,
    /// Explicit padding; zero.
    pub reserved: [u8; 7],
}

impl ActuatorCommand {
    /// The mode this command was produced in.
    ///
    /// # Errors
    ///
    /// [`MessageError::InvalidDiscriminant`] if the byte is not a [`CommandMode`].
    #[inline]
    pub fn mode(&self) -> Result<CommandMode, MessageError> {
        CommandMode::try_from(self.mode).map_err(|e| e.in_field("mode"))
    }

    /// Sets `tau_comb_r_nm` and its split into `tau_engine_nm` / `tau_brake_r_nm`.
    #[inline]
    pub fn set_tau_comb_r(&mut self, tau_comb_r_nm: f64) {
        self.tau_comb_r_nm = tau_comb_r_nm;
        self.tau_engine_nm = tau_comb_r_nm.max(0.0);
        self.tau_brake_r_nm = tau_comb_r_nm.min(0.0);
    }

    /// See [`Message::validate`]: header, finite floats, torque signs, the rear split
    /// consistent with `tau_comb_r_nm`, a known mode byte, zero reserved bytes.
    ///
    /// # Errors
    ///
    /// The first violation, as a [`MessageError`].
    pub fn validate(&self) -> Result<(), MessageError> {
        self.header.validate()?;
        check_finite("delta_rad", self.delta_rad)?;
        check_finite("tau_engine_nm", self.tau_engine_nm)?;
        check_finite("tau_brake_r_nm", self.tau_brake_r_nm)?;
        check_finite("tau_brake_f_nm", self.tau_brake_f_nm)?;
        check_finite("tau_comb_r_nm", self.tau_comb_r_nm)?;
        check_finite("s_m", self.s_m)?;
        if self.tau_engine_nm < 0.0 {
            return Err(MessageError::OutOfRange {
                field: "tau_engine_nm",
            });
        }
        if self.tau_brake_r_nm > 0.0 {
            return Err(MessageError::OutOfRange {
                field: "tau_brake_r_nm",
            });
        }
        if self.tau_brake_f_nm > 0.0 {
            return Err(MessageError::OutOfRange {
                field: "tau_brake_f_nm",
            });
        }
        if self.tau_engine_nm != self.tau_comb_r_nm.max(0.0) {
            return Err(MessageError::Inconsistent {
                field: "tau_engine_nm",
            });
        }
        if self.tau_brake_r_nm != self.tau_comb_r_nm.min(0.0) {
            return Err(MessageError::Inconsistent {
                field: "tau_brake_r_nm",
            });
        }
        self.mode()?;
        check_reserved("reserved", &self.reserved)
    }
}

impl Message for ActuatorCommand {
    const SERVICE: ServiceKind = ServiceKind::Command;

    fn header(&self) -> &Header {
        &self.header
    }

    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }

    fn validate(&self) -> Result<(), MessageError> {
        ActuatorCommand::validate(self)
    }
}
