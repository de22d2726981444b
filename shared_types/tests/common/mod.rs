//! Valid sample messages shared by the integration tests.

// Each test binary uses a different subset of these helpers.
#![allow(dead_code)]

use shared_types::{
    ActuatorCommand, CommandMode, Header, Health, HealthState, InsSample, InsValid, N_MAX, Plan,
    PlanStatus, Source, StateValidity, VehicleState, control_index,
};

pub fn ins(seq: u64) -> InsSample {
    InsSample {
        header: Header::new(Source::Plant, seq, 1_000 + seq),
        x_m: 12.5,
        y_m: -3.25,
        heading_rad: 0.125,
        vx_mps: 30.0,
        vy_mps: -0.5,
        yaw_rate_radps: 0.2,
        omega_r_radps: 83.0,
        d_fz_n: -150.0,
        valid: InsValid::ALL,
        reserved: [0; 4],
    }
}

pub fn state(seq: u64) -> VehicleState {
    VehicleState {
        header: Header::new(Source::Estimator, seq, 2_000 + seq),
        yaw_rate_radps: 0.2,
        speed_mps: 30.0,
        sideslip_rad: -0.016,
        omega_r_radps: 83.0,
        d_fz_n: -150.0,
        e_m: 0.75,
        dphi_rad: 0.01,
        s_m: 123.0 + seq as f64,
        ins_stamp_ns: 1_000 + seq,
        ins_seq: seq,
        validity: StateValidity::Valid.into(),
        reserved: [0; 7],
    }
}

pub fn plan(seq: u64) -> Plan {
    let mut plan = Plan {
        header: Header::new(Source::Controller, seq, 3_000 + seq),
        state_seq: seq,
        ins_stamp_ns: 1_000 + seq,
        s0_m: 123.0,
        ds_m: 2.5,
        solve_ns: 4_000_000,
        prepare_ns: 2_500_000,
        feedback_ns: 1_500_000,
        n_nodes: (N_MAX + 1) as u32,
        lap: 2,
        qp_iterations: 17,
        status: PlanStatus::IterationLimit.into(),
        ..Plan::default()
    };
    for (k, (u, x)) in plan.controls.iter_mut().zip(&mut plan.states).enumerate() {
        let kf = k as f64;
        *u = [0.01 * kf, 100.0 * kf - 2000.0, -10.0 * kf];
        *x = [0.2, 30.0 + kf, -0.01, 83.0, -150.0, 0.5, 0.01, 0.08 * kf];
    }
    debug_assert!(
        plan.controls
            .iter()
            .all(|u| u[control_index::TAU_BRAKE_F_NM] <= 0.0)
    );
    plan
}

pub fn command(seq: u64) -> ActuatorCommand {
    let mut cmd = ActuatorCommand {
        header: Header::new(Source::Actuator, seq, 4_000 + seq),
        delta_rad: 0.05,
        tau_brake_f_nm: -200.0,
        s_m: 124.5,
        plan_seq: seq,
        plan_age_ns: 3_500_000,
        mode: CommandMode::Tracking.into(),
        ..ActuatorCommand::default()
    };
    cmd.set_tau_comb_r(-1200.0);
    cmd
}

pub fn health(seq: u64) -> Health {
    Health {
        header: Header::new(Source::Controller, seq, 5_000 + seq),
        ticks: 1_000 + seq,
        misses: 3,
        rejects: 1,
        max_step_ns: 7_000_000,
        last_error_code: 0,
        pid: 4242,
        state: HealthState::Running.into(),
        reserved: [0; 7],
    }
}
