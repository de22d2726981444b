//! Raw INS-like samples: what the plant simulator (or a real INS) publishes.

use core::ops::BitOr;

use iceoryx2::prelude::ZeroCopySend;

use crate::{Header, Message, MessageError, ServiceKind, check_finite, check_reserved};

/// Which groups of an [`InsSample`] the sensor vouches for: a bit mask (`u32` on the wire; any
/// value is a valid Rust value, [`InsSample::validate`] rejects unknown bits).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, ZeroCopySend)]
#[type_name("ramp::v1::InsValid")]
#[repr(C)]
pub struct InsValid {
    /// The raw bits.
    pub bits: u32,
}

impl InsValid {
    /// Nothing is valid.
    pub const NONE: Self = Self { bits: 0 };
    /// `x_m`, `y_m`, `heading_rad`.
    pub const POSE: Self = Self { bits: 1 << 0 };
    /// `vx_mps`, `vy_mps`.
    pub const VELOCITY: Self = Self { bits: 1 << 1 };
    /// `yaw_rate_radps`.
    pub const YAW_RATE: Self = Self { bits: 1 << 2 };
    /// `omega_r_radps`.
    pub const WHEEL_SPEED: Self = Self { bits: 1 << 3 };
    /// `d_fz_n` (optional: a real INS does not measure load transfer; the estimator then
    /// estimates it itself).
    pub const LOAD_TRANSFER: Self = Self { bits: 1 << 4 };
    /// Every defined bit.
    pub const ALL: Self = Self { bits: 0b1_1111 };

    /// Whether every bit of `other` is set in `self`.
    #[inline]
    pub const fn contains(self, other: Self) -> bool {
        self.bits & other.bits == other.bits
    }

    /// Bits set that have no meaning.
    #[inline]
    pub const fn unknown_bits(self) -> u32 {
        self.bits & !Self::ALL.bits
    }
}

impl BitOr for InsValid {
    type Output = Self;

    #[inline]
    fn bitor(self, rhs: Self) -> Self {
        Self {
            bits: self.bits | rhs.bits,
        }
    }
}

/// One INS-like sample (96 bytes, align 8), published at 100–250 Hz on the `ins` service.
///
/// Pose in the global (track) frame, velocities in the body frame (x forward, y left), angles
/// counter-clockwise positive. Every float must be finite even when its [`InsValid`] bit is
/// clear (write 0 then), so that validation does not depend on the flags.
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("ramp::v1::InsSample")]
#[repr(C)]
pub struct InsSample {
    /// Common header; `stamp_ns` is the time of the measurement.
    pub header: Header,
    /// Global position of the centre of gravity, x (m).
    pub x_m: f64,
    /// Global position of the centre of gravity, y (m).
    pub y_m: f64,
    /// Heading of the body x axis against the global x axis (rad, not wrapped).
    pub heading_rad: f64,
    /// Body-frame longitudinal velocity (m/s).
    pub vx_mps: f64,
    /// Body-frame lateral velocity (m/s, positive to the left).
    pub vy_mps: f64,
    /// Yaw rate (rad/s, counter-clockwise positive): the model's `r`.
    pub yaw_rate_radps: f64,
    /// Rear wheel angular speed (rad/s): the model's `omega_r`.
    pub omega_r_radps: f64,
    /// Longitudinal load transfer `dFz` (N), if the source knows it (see
    /// [`InsValid::LOAD_TRANSFER`]); the plant simulator does.
    pub d_fz_n: f64,
    /// Which groups above are valid.
    pub valid: InsValid,
    /// Explicit padding; zero.
    pub reserved: [u8; 4],
}

impl InsSample {
    /// See [`Message::validate`]: header, finite floats, known flag bits, zero reserved bytes.
    ///
    /// # Errors
    ///
    /// The first violation, as a [`MessageError`].
    pub fn validate(&self) -> Result<(), MessageError> {
        self.header.validate()?;
        check_finite("x_m", self.x_m)?;
        check_finite("y_m", self.y_m)?;
        check_finite("heading_rad", self.heading_rad)?;
        check_finite("vx_mps", self.vx_mps)?;
        check_finite("vy_mps", self.vy_mps)?;
        check_finite("yaw_rate_radps", self.yaw_rate_radps)?;
        check_finite("omega_r_radps", self.omega_r_radps)?;
        check_finite("d_fz_n", self.d_fz_n)?;
        let unknown = self.valid.unknown_bits();
        if unknown != 0 {
            return Err(MessageError::UnknownFlags {
                field: "valid",
                bits: unknown,
            });
        }
        check_reserved("reserved", &self.reserved)
    }
}

impl Message for InsSample {
    const SERVICE: ServiceKind = ServiceKind::Ins;

    fn header(&self) -> &Header {
        &self.header
    }

    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }

    fn validate(&self) -> Result<(), MessageError> {
        InsSample::validate(self)
    }
}
