//! The path-relative vehicle state published by `estimator_bridge`.

use iceoryx2::prelude::ZeroCopySend;

use crate::wire_enum::wire_enum;
use crate::{
    Header, Message, MessageError, ServiceKind, UnknownDiscriminant, check_finite, check_reserved,
};

wire_enum! {
    /// Why `estimator_bridge` rejected an INS sample.
    pub enum RejectReason {
        /// The sample held NaN or infinity (or failed [`InsSample::validate`](crate::InsSample::validate)).
        NonFinite = 1,
        /// The pose or velocity jumped further than physically possible since the last sample.
        Jump = 2,
        /// The sample's stamp or sequence number is not newer than the last accepted one.
        OutOfOrder = 3,
        /// No sample arrived within the estimator's staleness limit.
        Stale = 4,
    }
}

/// Whether a [`VehicleState`] may be used.
///
/// On the wire it is one byte ([`VehicleState::validity`]): 0 is [`StateValidity::Valid`] and
/// `n > 0` is `Rejected(RejectReason n)`; [`StateValidity::as_u8`] and `TryFrom<u8>` convert.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum StateValidity {
    /// The state was estimated from an accepted sample.
    Valid,
    /// The latest sample was rejected; the numeric fields repeat the last accepted state.
    Rejected(RejectReason),
}

impl StateValidity {
    /// The byte this value travels as.
    #[inline]
    pub const fn as_u8(self) -> u8 {
        match self {
            Self::Valid => 0,
            Self::Rejected(reason) => reason.as_u8(),
        }
    }
}

impl From<StateValidity> for u8 {
    #[inline]
    fn from(value: StateValidity) -> u8 {
        value.as_u8()
    }
}

impl TryFrom<u8> for StateValidity {
    type Error = UnknownDiscriminant;

    #[inline]
    fn try_from(byte: u8) -> Result<Self, Self::Error> {
        if byte == 0 {
            Ok(Self::Valid)
        } else {
            RejectReason::try_from(byte).map(Self::Rejected)
        }
    }
}

/// The vehicle state relative to the reference path (112 bytes, align 8), published on the
/// `state` service once per INS sample.
///
/// The eight numeric fields are the model's time-domain state `(r, v, beta, omega_r, dFz, e,
/// dphi, s)` in that order ([`VehicleState::to_array`]). Signs: `e > 0` left of the path,
/// `kappa > 0` in left turns, `dphi` is the angle of the velocity vector against the path
/// tangent. All numeric fields are always finite, also when the state is rejected (they then
/// repeat the last accepted state, or are zero before the first one).
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("ramp::v1::VehicleState")]
#[repr(C)]
pub struct VehicleState {
    /// Common header; `stamp_ns` is when the estimator published.
    pub header: Header,
    /// Yaw rate `r` (rad/s).
    pub yaw_rate_radps: f64,
    /// Speed `v`, the magnitude of the CG velocity (m/s, `>= 0`).
    pub speed_mps: f64,
    /// Sideslip angle `beta` at the CG (rad).
    pub sideslip_rad: f64,
    /// Rear wheel angular speed `omega_r` (rad/s).
    pub omega_r_radps: f64,
    /// Longitudinal load transfer `dFz` (N).
    pub d_fz_n: f64,
    /// Lateral offset `e` from the reference path (m, left positive).
    pub e_m: f64,
    /// Heading error `dphi` of the velocity vector against the path tangent (rad).
    pub dphi_rad: f64,
    /// Arc length `s` along the reference path (m).
    pub s_m: f64,
    /// `header.stamp_ns` of the [`InsSample`](crate::InsSample) this state came from.
    pub ins_stamp_ns: u64,
    /// `header.seq` of that sample.
    pub ins_seq: u64,
    /// Raw [`StateValidity`]; read it with [`VehicleState::validity`].
    pub validity: u8,
    /// Explicit padding; zero.
    pub reserved: [u8; 7],
}

impl VehicleState {
    /// Number of numeric state fields.
    pub const DIM: usize = 8;

    /// The validity of this state.
    ///
    /// # Errors
    ///
    /// [`MessageError::InvalidDiscriminant`] if the byte is not a [`StateValidity`].
    #[inline]
    pub fn validity(&self) -> Result<StateValidity, MessageError> {
        StateValidity::try_from(self.validity).map_err(|e| e.in_field("validity"))
    }

    /// The state as the model's vector `(r, v, beta, omega_r, dFz, e, dphi, s)`.
    #[inline]
    pub const fn to_array(&self) -> [f64; 8] {
        [
            self.yaw_rate_radps,
            self.speed_mps,
            self.sideslip_rad,
            self.omega_r_radps,
            self.d_fz_n,
            self.e_m,
            self.dphi_rad,
            self.s_m,
        ]
    }

    /// Writes the model's vector `(r, v, beta, omega_r, dFz, e, dphi, s)` into the numeric
    /// fields.
    #[inline]
    pub const fn set_from_array(&mut self, x: &[f64; 8]) {
        self.yaw_rate_radps = x[0];
        self.speed_mps = x[1];
        self.sideslip_rad = x[2];
        self.omega_r_radps = x[3];
        self.d_fz_n = x[4];
        self.e_m = x[5];
        self.dphi_rad = x[6];
        self.s_m = x[7];
    }

    /// See [`Message::validate`]: header, finite numeric fields, `speed_mps >= 0`, a known
    /// validity byte, zero reserved bytes.
    ///
    /// # Errors
    ///
    /// The first violation, as a [`MessageError`].
    pub fn validate(&self) -> Result<(), MessageError> {
        self.header.validate()?;
        check_finite("yaw_rate_radps", self.yaw_rate_radps)?;
        check_finite("speed_mps", self.speed_mps)?;
        check_finite("sideslip_rad", self.sideslip_rad)?;
        check_finite("omega_r_radps", self.omega_r_radps)?;
        check_finite("d_fz_n", self.d_fz_n)?;
        check_finite("e_m", self.e_m)?;
        check_finite("dphi_rad", self.dphi_rad)?;
        check_finite("s_m", self.s_m)?;
        if self.speed_mps < 0.0 {
            return Err(MessageError::OutOfRange { field: "speed_mps" });
        }
        self.validity()?;
        check_reserved("reserved", &self.reserved)
    }
}

impl Message for VehicleState {
    const SERVICE: ServiceKind = ServiceKind::State;

    fn header(&self) -> &Header {
        &self.header
    }

    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }

    fn validate(&self) -> Result<(), MessageError> {
        VehicleState::validate(self)
    }
}
