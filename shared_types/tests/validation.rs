//! `validate()` rejects every malformed message: non-finite floats, out-of-range values, wrong
//! torque signs, unknown enum bytes and flags, non-zero reserved bytes; and any byte pattern is
//! a valid Rust value of every message (checked by reading random bytes as messages).

mod common;

use shared_types::{
    ActuatorCommand, CommandMode, Health, HealthState, InsSample, InsValid, Message, MessageError,
    N_NODES_MAX, Plan, PlanStatus, RejectReason, Source, StateValidity, UnknownDiscriminant,
    VehicleState, control_index,
};

type FloatField<T> = (&'static str, fn(&mut T) -> &mut f64);

fn assert_rejects_non_finite<T: Message>(valid: T, fields: &[FloatField<T>]) {
    assert_eq!(valid.validate(), Ok(()));
    for &(name, get) in fields {
        for bad in [f64::NAN, -f64::NAN, f64::INFINITY, f64::NEG_INFINITY] {
            let mut msg = valid;
            *get(&mut msg) = bad;
            assert_eq!(
                msg.validate(),
                Err(MessageError::NonFinite { field: name }),
                "{name} = {bad}"
            );
        }
    }
}

/// Sets a raw enum byte to each of the 256 values; validation must succeed exactly for the
/// bytes `accepts` accepts and fail with `InvalidDiscriminant` otherwise.
fn assert_discriminant_checked<T: Message>(
    valid: T,
    field: &'static str,
    get: fn(&mut T) -> &mut u8,
    accepts: fn(u8) -> bool,
) {
    let mut accepted = 0;
    for byte in 0..=u8::MAX {
        let mut msg = valid;
        *get(&mut msg) = byte;
        if accepts(byte) {
            accepted += 1;
            assert_eq!(msg.validate(), Ok(()), "{field} = {byte}");
        } else {
            assert_eq!(
                msg.validate(),
                Err(MessageError::InvalidDiscriminant { field, value: byte }),
                "{field} = {byte}"
            );
        }
    }
    assert!(accepted > 0);
}

fn assert_reserved_checked<T: Message>(
    valid: T,
    field: &'static str,
    get: fn(&mut T) -> &mut [u8],
) {
    let mut probe = valid;
    let len = get(&mut probe).len();
    for i in 0..len {
        let mut msg = valid;
        get(&mut msg)[i] = 0x5a;
        assert_eq!(msg.validate(), Err(MessageError::ReservedNonZero { field }));
    }
}

fn assert_header_checked<T: Message>(valid: T) {
    let mut msg = valid;
    msg.header_mut().source = 0;
    assert_eq!(
        msg.validate(),
        Err(MessageError::InvalidDiscriminant {
            field: "header.source",
            value: 0
        })
    );
    assert_discriminant_checked(
        valid,
        "header.source",
        |m| &mut m.header_mut().source,
        |b| Source::try_from(b).is_ok(),
    );
    assert_reserved_checked(valid, "header.reserved", |m| &mut m.header_mut().reserved);
}

#[test]
fn valid_samples_pass_and_defaults_fail() {
    assert_eq!(common::ins(1).validate(), Ok(()));
    assert_eq!(common::state(1).validate(), Ok(()));
    assert_eq!(common::plan(1).validate(), Ok(()));
    assert_eq!(common::command(1).validate(), Ok(()));
    assert_eq!(common::health(1).validate(), Ok(()));

    // A blank (all-zero) message has no source: it must never pass.
    let unset = Err(MessageError::InvalidDiscriminant {
        field: "header.source",
        value: 0,
    });
    assert_eq!(InsSample::default().validate(), unset);
    assert_eq!(VehicleState::default().validate(), unset);
    assert_eq!(Plan::default().validate(), unset);
    assert_eq!(ActuatorCommand::default().validate(), unset);
    assert_eq!(Health::default().validate(), unset);
}

#[test]
fn ins_sample_rejections() {
    let valid = common::ins(7);
    assert_rejects_non_finite(
        valid,
        &[
            ("x_m", |m| &mut m.x_m),
            ("y_m", |m| &mut m.y_m),
            ("heading_rad", |m| &mut m.heading_rad),
            ("vx_mps", |m| &mut m.vx_mps),
            ("vy_mps", |m| &mut m.vy_mps),
            ("yaw_rate_radps", |m| &mut m.yaw_rate_radps),
            ("omega_r_radps", |m| &mut m.omega_r_radps),
            ("d_fz_n", |m| &mut m.d_fz_n),
        ],
    );
    assert_header_checked(valid);
    assert_reserved_checked(valid, "reserved", |m| &mut m.reserved);

    for bit in 5..32 {
        let mut msg = valid;
        msg.valid.bits |= 1 << bit;
        assert_eq!(
            msg.validate(),
            Err(MessageError::UnknownFlags {
                field: "valid",
                bits: 1 << bit
            })
        );
    }
    let mut msg = valid;
    msg.valid = InsValid::POSE | InsValid::VELOCITY;
    assert_eq!(msg.validate(), Ok(()));
    assert!(msg.valid.contains(InsValid::POSE));
    assert!(!msg.valid.contains(InsValid::LOAD_TRANSFER));
}

#[test]
fn vehicle_state_rejections() {
    let valid = common::state(7);
    assert_rejects_non_finite(
        valid,
        &[
            ("yaw_rate_radps", |m| &mut m.yaw_rate_radps),
            ("speed_mps", |m| &mut m.speed_mps),
            ("sideslip_rad", |m| &mut m.sideslip_rad),
            ("omega_r_radps", |m| &mut m.omega_r_radps),
            ("d_fz_n", |m| &mut m.d_fz_n),
            ("e_m", |m| &mut m.e_m),
            ("dphi_rad", |m| &mut m.dphi_rad),
            ("s_m", |m| &mut m.s_m),
        ],
    );
    assert_header_checked(valid);
    assert_reserved_checked(valid, "reserved", |m| &mut m.reserved);
    assert_discriminant_checked(valid, "validity", |m| &mut m.validity, |b| b <= 4);

    let mut msg = valid;
    msg.speed_mps = -0.1;
    assert_eq!(
        msg.validate(),
        Err(MessageError::OutOfRange { field: "speed_mps" })
    );

    // A rejected state is a valid message that says "rejected".
    let mut msg = valid;
    msg.validity = StateValidity::Rejected(RejectReason::Jump).into();
    assert_eq!(msg.validate(), Ok(()));
    assert_eq!(
        msg.validity(),
        Ok(StateValidity::Rejected(RejectReason::Jump))
    );

    let x = valid.to_array();
    let mut copy = VehicleState::default();
    copy.set_from_array(&x);
    assert_eq!(copy.to_array(), x);
    assert_eq!(x[1], valid.speed_mps);
    assert_eq!(x[7], valid.s_m);
}

#[test]
fn plan_rejections() {
    let valid = common::plan(7);
    assert_rejects_non_finite(
        valid,
        &[("s0_m", |m| &mut m.s0_m), ("ds_m", |m| &mut m.ds_m)],
    );
    assert_header_checked(valid);
    assert_reserved_checked(valid, "reserved", |m| &mut m.reserved);
    assert_discriminant_checked(
        valid,
        "status",
        |m| &mut m.status,
        |b| PlanStatus::try_from(b).is_ok(),
    );

    // NaN in any used entry of either array.
    for k in 0..N_NODES_MAX {
        for j in 0..3 {
            let mut msg = valid;
            msg.controls[k][j] = f64::NAN;
            assert_eq!(
                msg.validate(),
                Err(MessageError::NonFinite { field: "controls" })
            );
        }
        for j in 0..8 {
            let mut msg = valid;
            msg.states[k][j] = f64::INFINITY;
            assert_eq!(
                msg.validate(),
                Err(MessageError::NonFinite { field: "states" })
            );
        }
    }
    // Rows past n_nodes are not looked at.
    let mut msg = valid;
    msg.n_nodes = 10;
    msg.controls[10][0] = f64::NAN;
    msg.states[N_NODES_MAX - 1][3] = f64::NAN;
    assert_eq!(msg.validate(), Ok(()));
    assert_eq!(msg.used_controls().len(), 10);
    assert_eq!(msg.used_states().len(), 10);

    for n in [0, 1, N_NODES_MAX as u32 + 1, 1000, u32::MAX] {
        let mut msg = valid;
        msg.n_nodes = n;
        assert_eq!(
            msg.validate(),
            Err(MessageError::OutOfRange { field: "n_nodes" }),
            "n_nodes = {n}"
        );
        // The accessors never panic on a bad count.
        assert!(msg.used_controls().len() <= N_NODES_MAX);
    }
    for n in [2, N_NODES_MAX as u32] {
        let mut msg = valid;
        msg.n_nodes = n;
        assert_eq!(msg.validate(), Ok(()));
    }

    for ds in [0.0, -0.0, -2.5] {
        let mut msg = valid;
        msg.ds_m = ds;
        assert_eq!(
            msg.validate(),
            Err(MessageError::OutOfRange { field: "ds_m" })
        );
    }

    let mut msg = valid;
    msg.controls[3][control_index::TAU_BRAKE_F_NM] = 1.0;
    assert_eq!(
        msg.validate(),
        Err(MessageError::OutOfRange { field: "controls" })
    );

    assert_eq!(valid.node_s_m(4), valid.s0_m + 4.0 * valid.ds_m);
}

#[test]
fn actuator_command_rejections() {
    let valid = common::command(7);
    assert_rejects_non_finite(
        valid,
        &[
            ("delta_rad", |m| &mut m.delta_rad),
            ("tau_engine_nm", |m| &mut m.tau_engine_nm),
            ("tau_brake_r_nm", |m| &mut m.tau_brake_r_nm),
            ("tau_brake_f_nm", |m| &mut m.tau_brake_f_nm),
            ("tau_comb_r_nm", |m| &mut m.tau_comb_r_nm),
            ("s_m", |m| &mut m.s_m),
        ],
    );
    assert_header_checked(valid);
    assert_reserved_checked(valid, "reserved", |m| &mut m.reserved);
    assert_discriminant_checked(
        valid,
        "mode",
        |m| &mut m.mode,
        |b| CommandMode::try_from(b).is_ok(),
    );

    let mut msg = valid;
    msg.set_tau_comb_r(1500.0);
    assert_eq!((msg.tau_engine_nm, msg.tau_brake_r_nm), (1500.0, 0.0));
    assert_eq!(msg.validate(), Ok(()));
    msg.set_tau_comb_r(0.0);
    assert_eq!(msg.validate(), Ok(()));

    let mut msg = valid;
    msg.set_tau_comb_r(-10.0);
    msg.tau_engine_nm = -10.0;
    assert_eq!(
        msg.validate(),
        Err(MessageError::OutOfRange {
            field: "tau_engine_nm"
        })
    );

    let mut msg = valid;
    msg.set_tau_comb_r(10.0);
    msg.tau_brake_r_nm = 10.0;
    assert_eq!(
        msg.validate(),
        Err(MessageError::OutOfRange {
            field: "tau_brake_r_nm"
        })
    );

    let mut msg = valid;
    msg.tau_brake_f_nm = 0.5;
    assert_eq!(
        msg.validate(),
        Err(MessageError::OutOfRange {
            field: "tau_brake_f_nm"
        })
    );

    // The split must agree with the combined torque.
    let mut msg = valid;
    msg.set_tau_comb_r(800.0);
    msg.tau_engine_nm = 700.0;
    assert_eq!(
        msg.validate(),
        Err(MessageError::Inconsistent {
            field: "tau_engine_nm"
        })
    );
    let mut msg = valid;
    msg.set_tau_comb_r(-800.0);
    msg.tau_brake_r_nm = -700.0;
    assert_eq!(
        msg.validate(),
        Err(MessageError::Inconsistent {
            field: "tau_brake_r_nm"
        })
    );
}

#[test]
fn health_rejections() {
    let valid = common::health(7);
    assert_header_checked(valid);
    assert_reserved_checked(valid, "reserved", |m| &mut m.reserved);
    assert_discriminant_checked(
        valid,
        "state",
        |m| &mut m.state,
        |b| HealthState::try_from(b).is_ok(),
    );
    let mut msg = valid;
    msg.misses = msg.ticks + 1;
    assert_eq!(
        msg.validate(),
        Err(MessageError::OutOfRange { field: "misses" })
    );
}

#[test]
fn wire_enums_round_trip_and_reject_unknown_bytes() {
    fn check<E>(all: &[E], reject: impl Iterator<Item = u8>)
    where
        E: Copy + Eq + core::fmt::Debug + Into<u8> + TryFrom<u8, Error = UnknownDiscriminant>,
    {
        for &e in all {
            assert_eq!(E::try_from(e.into()), Ok(e));
        }
        for b in reject {
            assert_eq!(E::try_from(b), Err(UnknownDiscriminant(b)));
        }
    }
    check(Source::ALL, [0].into_iter().chain(7..=255));
    check(RejectReason::ALL, [0].into_iter().chain(5..=255));
    check(PlanStatus::ALL, 6..=255);
    check(CommandMode::ALL, 4..=255);
    check(HealthState::ALL, 4..=255);

    assert_eq!(Source::ALL.len(), 6);
    assert_eq!(PlanStatus::ALL.len(), 6);
    assert!(PlanStatus::IterationLimit.is_fresh());
    assert!(PlanStatus::Converged.is_fresh());
    assert!(!PlanStatus::Held.is_fresh());
    assert!(!PlanStatus::InvalidState.is_fresh());

    let all_validities = [StateValidity::Valid].into_iter().chain(
        RejectReason::ALL
            .iter()
            .map(|&r| StateValidity::Rejected(r)),
    );
    for (byte, v) in all_validities.enumerate() {
        assert_eq!(v.as_u8() as usize, byte);
        assert_eq!(StateValidity::try_from(byte as u8), Ok(v));
    }
    assert_eq!(StateValidity::try_from(5), Err(UnknownDiscriminant(5)));
}

/// xorshift64*: deterministic pseudo-random bytes without a dependency.
struct Bytes(u64);

impl Bytes {
    fn fill(&mut self, buf: &mut [u8]) {
        for b in buf {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            *b = (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 56) as u8;
        }
    }
}

/// Reads `T` from arbitrary bytes, as a subscriber reads whatever a publisher wrote.
fn from_bytes<T: Message>(bytes: &[u8]) -> T {
    assert_eq!(bytes.len(), size_of::<T>());
    // SAFETY: the length matches, `read_unaligned` needs no alignment, and every field of every
    // message (f64, integers, u8 arrays; no bool, no enum, no reference) accepts every bit
    // pattern: that is the property this test exercises.
    unsafe { core::ptr::read_unaligned(bytes.as_ptr().cast::<T>()) }
}

fn garbage_is_harmless<T: Message>(rng: &mut Bytes) {
    let mut buf = vec![0u8; size_of::<T>()];
    let mut rejected = 0;
    for _ in 0..2000 {
        rng.fill(&mut buf);
        let msg: T = from_bytes(&buf);
        // Accessors and validation must neither panic nor misbehave on garbage.
        let _ = msg.header().source();
        if msg.validate().is_err() {
            rejected += 1;
        }
    }
    assert_eq!(rejected, 2000, "{}", core::any::type_name::<T>());
}

#[test]
fn random_bytes_are_valid_values_and_rejected() {
    let mut rng = Bytes(0x9e37_79b9_7f4a_7c15);
    garbage_is_harmless::<InsSample>(&mut rng);
    garbage_is_harmless::<VehicleState>(&mut rng);
    garbage_is_harmless::<Plan>(&mut rng);
    garbage_is_harmless::<ActuatorCommand>(&mut rng);
    garbage_is_harmless::<Health>(&mut rng);

    // Garbage enum bytes through the accessors.
    let mut plan: Plan = common::plan(1);
    plan.status = 0xff;
    assert_eq!(
        plan.status(),
        Err(MessageError::InvalidDiscriminant {
            field: "status",
            value: 0xff
        })
    );
    let mut cmd = common::command(1);
    cmd.mode = 0x80;
    assert!(cmd.mode().is_err());
    let mut health = common::health(1);
    health.state = 9;
    assert!(health.state().is_err());
}

#[test]
fn errors_display() {
    let errors = [
        MessageError::NonFinite { field: "x_m" },
        MessageError::OutOfRange { field: "n_nodes" },
        MessageError::InvalidDiscriminant {
            field: "status",
            value: 9,
        },
        MessageError::UnknownFlags {
            field: "valid",
            bits: 0x20,
        },
        MessageError::ReservedNonZero { field: "reserved" },
        MessageError::Inconsistent {
            field: "tau_engine_nm",
        },
    ];
    for e in errors {
        let text = e.to_string();
        assert!(text.starts_with("MessageError::"), "{text}");
    }
}
