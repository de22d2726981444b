//! Pins the wire layout of every message: size, alignment, every field offset, and the absence
//! of implicit padding. A failure here means the layout changed: bump `PROTOCOL_VERSION` and the
//! `type_name`s, then update the numbers.

use core::mem::{align_of, offset_of, size_of};

use iceoryx2::prelude::ZeroCopySend;
use shared_types::{
    ActuatorCommand, CONTROL_DIM, Header, Health, InsSample, InsValid, Message, N_MAX, N_NODES_MAX,
    PROTOCOL_VERSION, Plan, STATE_DIM, VehicleState,
};

/// Asserts that `T`'s fields, given as `(offset, size)` in declaration order, start at 0, follow
/// each other without gaps and end at `size_of::<T>()`: no implicit padding anywhere.
fn assert_dense<T>(fields: &[(usize, usize)]) {
    let mut end = 0;
    for (i, &(offset, size)) in fields.iter().enumerate() {
        assert_eq!(
            offset,
            end,
            "gap before field #{i} of {}",
            core::any::type_name::<T>()
        );
        end = offset + size;
    }
    assert_eq!(
        end,
        size_of::<T>(),
        "trailing padding in {}",
        core::any::type_name::<T>()
    );
}

macro_rules! field {
    ($t:ty, $f:ident) => {{
        let size = {
            fn size_of_field<F>(_: fn(&$t) -> &F) -> usize {
                size_of::<F>()
            }
            size_of_field(|m: &$t| &m.$f)
        };
        (offset_of!($t, $f), size)
    }};
}

fn assert_copy_message<T: Message>() {}

#[test]
fn constants() {
    assert_eq!(N_MAX, 64);
    assert_eq!(N_NODES_MAX, 65);
    assert_eq!(CONTROL_DIM, 3);
    assert_eq!(STATE_DIM, 8);
    assert_eq!(PROTOCOL_VERSION, 1);
}

#[test]
fn header_layout() {
    assert_eq!(size_of::<Header>(), 24);
    assert_eq!(align_of::<Header>(), 8);
    let fields = [
        field!(Header, seq),
        field!(Header, stamp_ns),
        field!(Header, source),
        field!(Header, reserved),
    ];
    assert_eq!(fields.map(|f| f.0), [0, 8, 16, 17]);
    assert_dense::<Header>(&fields);
}

#[test]
fn ins_sample_layout() {
    assert_eq!(size_of::<InsSample>(), 96);
    assert_eq!(align_of::<InsSample>(), 8);
    assert_eq!(size_of::<InsValid>(), 4);
    let fields = [
        field!(InsSample, header),
        field!(InsSample, x_m),
        field!(InsSample, y_m),
        field!(InsSample, heading_rad),
        field!(InsSample, vx_mps),
        field!(InsSample, vy_mps),
        field!(InsSample, yaw_rate_radps),
        field!(InsSample, omega_r_radps),
        field!(InsSample, d_fz_n),
        field!(InsSample, valid),
        field!(InsSample, reserved),
    ];
    assert_eq!(
        fields.map(|f| f.0),
        [0, 24, 32, 40, 48, 56, 64, 72, 80, 88, 92]
    );
    assert_dense::<InsSample>(&fields);
}

#[test]
fn vehicle_state_layout() {
    assert_eq!(size_of::<VehicleState>(), 112);
    assert_eq!(align_of::<VehicleState>(), 8);
    let fields = [
        field!(VehicleState, header),
        field!(VehicleState, yaw_rate_radps),
        field!(VehicleState, speed_mps),
        field!(VehicleState, sideslip_rad),
        field!(VehicleState, omega_r_radps),
        field!(VehicleState, d_fz_n),
        field!(VehicleState, e_m),
        field!(VehicleState, dphi_rad),
        field!(VehicleState, s_m),
        field!(VehicleState, ins_stamp_ns),
        field!(VehicleState, ins_seq),
        field!(VehicleState, validity),
        field!(VehicleState, reserved),
    ];
    assert_eq!(
        fields.map(|f| f.0),
        [0, 24, 32, 40, 48, 56, 64, 72, 80, 88, 96, 104, 105]
    );
    assert_dense::<VehicleState>(&fields);
}

#[test]
fn plan_layout() {
    assert_eq!(size_of::<Plan>(), 5816);
    assert_eq!(align_of::<Plan>(), 8);
    let fields = [
        field!(Plan, header),
        field!(Plan, state_seq),
        field!(Plan, ins_stamp_ns),
        field!(Plan, s0_m),
        field!(Plan, ds_m),
        field!(Plan, solve_ns),
        field!(Plan, prepare_ns),
        field!(Plan, feedback_ns),
        field!(Plan, n_nodes),
        field!(Plan, lap),
        field!(Plan, qp_iterations),
        field!(Plan, status),
        field!(Plan, flags),
        field!(Plan, reserved),
        field!(Plan, controls),
        field!(Plan, states),
    ];
    assert_eq!(
        fields.map(|f| f.0),
        [
            0, 24, 32, 40, 48, 56, 64, 72, 80, 84, 88, 92, 93, 94, 96, 1656
        ]
    );
    assert_eq!(fields[14].1, N_NODES_MAX * CONTROL_DIM * 8);
    assert_eq!(fields[15].1, N_NODES_MAX * STATE_DIM * 8);
    assert_dense::<Plan>(&fields);
}

#[test]
fn actuator_command_layout() {
    assert_eq!(size_of::<ActuatorCommand>(), 96);
    assert_eq!(align_of::<ActuatorCommand>(), 8);
    let fields = [
        field!(ActuatorCommand, header),
        field!(ActuatorCommand, delta_rad),
        field!(ActuatorCommand, tau_engine_nm),
        field!(ActuatorCommand, tau_brake_r_nm),
        field!(ActuatorCommand, tau_brake_f_nm),
        field!(ActuatorCommand, tau_comb_r_nm),
        field!(ActuatorCommand, s_m),
        field!(ActuatorCommand, plan_seq),
        field!(ActuatorCommand, plan_age_ns),
        field!(ActuatorCommand, mode),
        field!(ActuatorCommand, reserved),
    ];
    assert_eq!(
        fields.map(|f| f.0),
        [0, 24, 32, 40, 48, 56, 64, 72, 80, 88, 89]
    );
    assert_dense::<ActuatorCommand>(&fields);
}

#[test]
fn health_layout() {
    assert_eq!(size_of::<Health>(), 72);
    assert_eq!(align_of::<Health>(), 8);
    let fields = [
        field!(Health, header),
        field!(Health, ticks),
        field!(Health, misses),
        field!(Health, rejects),
        field!(Health, max_step_ns),
        field!(Health, last_error_code),
        field!(Health, pid),
        field!(Health, state),
        field!(Health, reserved),
    ];
    assert_eq!(fields.map(|f| f.0), [0, 24, 32, 40, 48, 56, 60, 64, 65]);
    assert_dense::<Health>(&fields);
}

#[test]
fn messages_are_copy_zero_copy_send_and_named() {
    assert_copy_message::<InsSample>();
    assert_copy_message::<VehicleState>();
    assert_copy_message::<Plan>();
    assert_copy_message::<ActuatorCommand>();
    assert_copy_message::<Health>();

    // SAFETY: `type_name` is `unsafe` only because implementors promise matching layouts across
    // languages; reading it is harmless.
    let names = unsafe {
        [
            <Header as ZeroCopySend>::type_name(),
            <InsSample as ZeroCopySend>::type_name(),
            <VehicleState as ZeroCopySend>::type_name(),
            <Plan as ZeroCopySend>::type_name(),
            <ActuatorCommand as ZeroCopySend>::type_name(),
            <Health as ZeroCopySend>::type_name(),
        ]
    };
    assert_eq!(
        names,
        [
            "ramp::v1::Header",
            "ramp::v1::InsSample",
            "ramp::v1::VehicleState",
            "ramp::v1::Plan",
            "ramp::v1::ActuatorCommand",
            "ramp::v1::Health",
        ]
    );
}
