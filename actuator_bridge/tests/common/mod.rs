//! Fixtures shared by the actuator's integration tests.
#![allow(dead_code)]

use shared_types::{
    CONTROL_DIM, Header, Plan, PlanStatus, Source, StateValidity, VehicleState, control_index,
};

/// 1 ms: one actuator tick.
pub const MS: u64 = 1_000_000;

/// A valid plan of `n` nodes from `s0` with spacing `ds`, stamped as computed from the state
/// with `ins_stamp_ns`; node `k` has controls `u(k)`.
pub fn plan(
    seq: u64,
    ins_stamp_ns: u64,
    s0: f64,
    ds: f64,
    n: usize,
    u: impl Fn(usize) -> [f64; CONTROL_DIM],
) -> Plan {
    let mut p = Plan {
        header: Header::new(Source::Controller, seq, ins_stamp_ns + 5 * MS),
        state_seq: seq,
        ins_stamp_ns,
        s0_m: s0,
        ds_m: ds,
        n_nodes: n as u32,
        status: PlanStatus::IterationLimit.as_u8(),
        ..Plan::default()
    };
    for k in 0..n {
        p.controls[k] = u(k);
        p.states[k][shared_types::state_index::V_MPS] = 25.0;
    }
    assert_eq!(p.validate(), Ok(()));
    p
}

/// A ramp of controls: `δ = 0.01 k`, `τ_comb,r = 500 k − 1000`, `τ_brakes,f = −100 k`.
pub fn ramp(k: usize) -> [f64; CONTROL_DIM] {
    let k = k as f64;
    let mut u = [0.0; CONTROL_DIM];
    u[control_index::DELTA_RAD] = 0.01 * k;
    u[control_index::TAU_COMB_R_NM] = 500.0 * k - 1000.0;
    u[control_index::TAU_BRAKE_F_NM] = -100.0 * k;
    u
}

/// A valid state at `s` with speed `v`, offset `e` and heading error `d_phi`, measured at
/// `ins_stamp_ns`.
pub fn state(seq: u64, ins_stamp_ns: u64, s: f64, v: f64, e: f64, d_phi: f64) -> VehicleState {
    let st = VehicleState {
        header: Header::new(Source::Estimator, seq, ins_stamp_ns + MS),
        speed_mps: v,
        omega_r_radps: v / 0.36,
        e_m: e,
        dphi_rad: d_phi,
        s_m: s,
        ins_stamp_ns,
        ins_seq: seq,
        validity: StateValidity::Valid.as_u8(),
        ..VehicleState::default()
    };
    assert_eq!(st.validate(), Ok(()));
    st
}
