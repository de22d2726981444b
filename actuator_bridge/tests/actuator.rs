//! The actuator's interpolation, torque split, plan-age modes, plan and state filtering, and
//! fallback commands.

mod common;

use actuator_bridge::{Actuator, ActuatorSettings, PlanReject, Tick, control_at};
use common::{MS, plan, ramp, state};
use model::VehicleConfig;
use shared_types::rt::{Clock, ManualClock, Task};
use shared_types::{
    ActuatorCommand, CommandMode, MessageError, RejectReason, StateValidity, control_index,
};

fn actuator() -> Actuator {
    Actuator::new(ActuatorSettings::default()).unwrap()
}

/// An actuator holding a short straight plan received at `t` = 1 s, which ends at s ≈ 112 m,
/// long before turn 1's apex (s ≈ 215 m); returns it and `t`.
fn with_short_straight_plan() -> (Actuator, u64) {
    let mut act = actuator();
    let t = 1_000 * MS;
    act.set_plan(&plan(1, t, 100.0, 3.0, 5, |_| [0.0, 0.0, 0.0]), t)
        .unwrap();
    (act, t)
}

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-12 * (1.0 + b.abs())
}

#[test]
fn controls_interpolate_between_nodes_and_hold_beyond_the_ends() {
    let p = plan(1, 0, 100.0, 3.0, 5, ramp);
    // At the nodes, exactly.
    for k in 0..5 {
        assert_eq!(control_at(&p, 100.0 + 3.0 * k as f64), ramp(k), "node {k}");
    }
    // A third of the way from node 1 to node 2.
    let u = control_at(&p, 104.0);
    let expect = [
        0.01 + 0.01 / 3.0,
        -500.0 + 500.0 / 3.0,
        -100.0 - 100.0 / 3.0,
    ];
    for i in 0..3 {
        assert!(close(u[i], expect[i]), "{u:?} vs {expect:?}");
    }
    // Held before the first node and after the last.
    assert_eq!(control_at(&p, 50.0), ramp(0));
    assert_eq!(control_at(&p, 99.999), ramp(0));
    assert_eq!(control_at(&p, 112.0), ramp(4));
    assert_eq!(control_at(&p, 1e6), ramp(4));
    // Two nodes is the smallest plan.
    let p2 = plan(1, 0, 0.0, 2.0, 2, ramp);
    assert!(close(control_at(&p2, 1.5)[0], 0.0075));
}

#[test]
fn step_interpolates_at_the_dead_reckoned_s() {
    let mut act = actuator();
    let t = 10_000 * MS;
    act.set_plan(&plan(1, t, 100.0, 3.0, 33, ramp), t).unwrap();
    let st = state(1, t, 100.5, 20.0, 0.3, 0.1);
    let mut out = ActuatorCommand::default();
    act.step(t + 5 * MS, Some(&st), &mut out);
    let s = 100.5 + 20.0 * 0.1f64.cos() * 0.005;
    assert!(close(out.s_m, s), "{} vs {s}", out.s_m);
    let u = control_at(act.plan().unwrap(), s);
    assert_eq!(out.mode(), Ok(CommandMode::Tracking));
    assert_eq!(out.delta_rad, u[control_index::DELTA_RAD]);
    assert_eq!(out.tau_comb_r_nm, u[control_index::TAU_COMB_R_NM]);
    assert_eq!(out.tau_brake_f_nm, u[control_index::TAU_BRAKE_F_NM]);
    assert_eq!((out.plan_seq, out.plan_age_ns), (1, 5 * MS));
    assert_eq!(out.validate(), Ok(()));
    // Without a new state the same state is extrapolated further...
    act.step(t + 9 * MS, None, &mut out);
    assert!(close(out.s_m, 100.5 + 20.0 * 0.1f64.cos() * 0.009));
    // ... beyond 100 ms, along the path at the speed the commanded braking leaves (the
    // estimator is silent; `with_the_estimator_silent_…` below).
    act.step(t + 140 * MS, None, &mut out);
    let capped = 100.5 + 20.0 * 0.1f64.cos() * 0.1;
    assert!(
        out.s_m > capped && out.s_m <= capped + 20.0 * 0.04 + 1e-9,
        "{}",
        out.s_m
    );
    // An older state changes nothing, a newer one replaces it.
    let blind = out.s_m;
    act.step(
        t + 141 * MS,
        Some(&state(0, t - MS, 50.0, 20.0, 0.0, 0.0)),
        &mut out,
    );
    assert!(out.s_m > blind && out.s_m < blind + 0.021, "{}", out.s_m);
    act.step(
        t + 141 * MS,
        Some(&state(2, t + 141 * MS, 103.0, 20.0, 0.0, 0.0)),
        &mut out,
    );
    assert_eq!(out.s_m, 103.0);
    assert_eq!(out.delta_rad, ramp(1)[0]);
    assert_eq!(out.header.seq, 5);
}

#[test]
fn invalid_states_are_not_used() {
    let mut act = actuator();
    act.set_plan(&plan(1, 0, 0.0, 3.0, 33, ramp), 0).unwrap();
    let mut out = ActuatorCommand::default();
    act.step(MS, Some(&state(1, 0, 10.0, 0.0, 0.0, 0.0)), &mut out);
    assert_eq!(out.s_m, 10.0);
    let mut bad = state(2, MS, 50.0, 0.0, 0.0, 0.0);
    bad.e_m = f64::NAN;
    act.step(2 * MS, Some(&bad), &mut out);
    let mut rejected = state(3, 2 * MS, 60.0, 0.0, 0.0, 0.0);
    rejected.validity = StateValidity::Rejected(RejectReason::Jump).as_u8();
    act.step(3 * MS, Some(&rejected), &mut out);
    assert_eq!(out.s_m, 10.0);
    assert_eq!(act.stats().states_rejected, 2);
}

#[test]
fn rear_torque_split_sums_back_and_respects_signs_and_limits() {
    let lim = VehicleConfig::builtin().limits;
    for tau in [
        -6000.0, -4000.0, -2500.0, -1.0, -0.0, 0.0, 1e-9, 1500.0, 3500.0, 5000.0,
    ] {
        let mut act = actuator();
        let p = plan(1, 0, 0.0, 3.0, 3, |_| [0.0, tau, 0.0]);
        act.set_plan(&p, 0).unwrap();
        let mut out = ActuatorCommand::default();
        act.step(MS, None, &mut out);
        assert_eq!(out.validate(), Ok(()), "tau {tau}");
        let clamped = tau.clamp(lim.tau_comb_r.min, lim.tau_comb_r.max);
        assert_eq!(out.tau_comb_r_nm, clamped);
        assert_eq!(out.tau_engine_nm + out.tau_brake_r_nm, clamped);
        assert!(out.tau_engine_nm >= 0.0 && out.tau_brake_r_nm <= 0.0);
        assert!(out.tau_engine_nm == 0.0 || out.tau_brake_r_nm == 0.0);
    }
    // Steering and front brake are clamped too.
    let mut act = actuator();
    act.set_plan(&plan(1, 0, 0.0, 3.0, 3, |_| [0.9, 0.0, -9000.0]), 0)
        .unwrap();
    let mut out = ActuatorCommand::default();
    act.step(MS, None, &mut out);
    assert_eq!((out.delta_rad, out.tau_brake_f_nm), (0.5, -3000.0));
}

#[test]
fn modes_change_at_the_thresholds_exactly_and_recover_on_a_new_plan() {
    let clock = ManualClock::new(1_000 * MS);
    let t0 = clock.now_ns();
    let mut act = actuator();
    let mut out = ActuatorCommand::default();
    let mut mode_at = |act: &mut Actuator, now: u64| {
        clock.set_ns(now);
        act.step(clock.now_ns(), None, &mut out);
        assert_eq!(out.validate(), Ok(()));
        out.mode().unwrap()
    };
    assert_eq!(mode_at(&mut act, t0), CommandMode::NoPlan);
    act.set_plan(&plan(1, t0, 0.0, 3.0, 33, ramp), t0).unwrap();
    assert_eq!(mode_at(&mut act, t0), CommandMode::Tracking);
    assert_eq!(mode_at(&mut act, t0 + 150 * MS), CommandMode::Tracking);
    assert_eq!(mode_at(&mut act, t0 + 150 * MS + 1), CommandMode::Stale);
    assert_eq!(mode_at(&mut act, t0 + 400 * MS), CommandMode::Stale);
    assert_eq!(act.time_in_fallback_ns(t0 + 400 * MS), 0);
    assert_eq!(mode_at(&mut act, t0 + 400 * MS + 1), CommandMode::Fallback);
    assert_eq!(mode_at(&mut act, t0 + 450 * MS), CommandMode::Fallback);
    assert_eq!(act.time_in_fallback_ns(t0 + 450 * MS), 50 * MS - 1);
    // A fresh plan (computed from a state 2 ms old) tracks at once.
    let now = t0 + 500 * MS;
    act.set_plan(&plan(2, now - 2 * MS, 0.0, 3.0, 33, ramp), now)
        .unwrap();
    assert_eq!(mode_at(&mut act, now), CommandMode::Tracking);
    assert_eq!(act.time_in_fallback_ns(now), 100 * MS - 1);
    assert_eq!(act.time_in_fallback_ns(now + 10 * MS), 100 * MS - 1);
    assert_eq!(act.stats().fallback_episodes, 1);
    // A plan that was held by the controller keeps its age: a newer seq with the old
    // `ins_stamp_ns` is taken, but it stays in the mode its age says.
    let held = plan(3, now - 2 * MS, 0.0, 3.0, 33, ramp);
    act.set_plan(&held, now + 300 * MS).unwrap();
    assert_eq!(mode_at(&mut act, now + 300 * MS), CommandMode::Stale);
    let s = act.stats();
    assert_eq!(s.ticks, 9);
    assert_eq!(s.mode_ticks, [3, 3, 2, 1]);
}

#[test]
fn invalid_and_old_plans_are_ignored_and_the_old_plan_kept() {
    let mut act = actuator();
    let t = 1_000 * MS;
    let good = plan(5, t, 0.0, 3.0, 33, ramp);
    act.set_plan(&good, t).unwrap();
    let mut before = ActuatorCommand::default();
    act.step(t + MS, None, &mut before);

    let mut nan = plan(6, t + MS, 0.0, 3.0, 33, ramp);
    nan.controls[7][0] = f64::NAN;
    let mut nan_state = plan(6, t + MS, 0.0, 3.0, 33, ramp);
    nan_state.states[32][1] = f64::INFINITY;
    let mut too_few = plan(6, t + MS, 0.0, 3.0, 33, ramp);
    too_few.n_nodes = 1;
    let mut too_many = plan(6, t + MS, 0.0, 3.0, 33, ramp);
    too_many.n_nodes = 66;
    let mut no_spacing = plan(6, t + MS, 0.0, 3.0, 33, ramp);
    no_spacing.ds_m = 0.0;
    let mut pushing_brake = plan(6, t + MS, 0.0, 3.0, 33, ramp);
    pushing_brake.controls[0][2] = 10.0;
    let mut bad_status = plan(6, t + MS, 0.0, 3.0, 33, ramp);
    bad_status.status = 200;
    let cases = [
        (
            nan,
            PlanReject::Invalid(MessageError::NonFinite { field: "controls" }),
        ),
        (
            nan_state,
            PlanReject::Invalid(MessageError::NonFinite { field: "states" }),
        ),
        (
            too_few,
            PlanReject::Invalid(MessageError::OutOfRange { field: "n_nodes" }),
        ),
        (
            too_many,
            PlanReject::Invalid(MessageError::OutOfRange { field: "n_nodes" }),
        ),
        (
            no_spacing,
            PlanReject::Invalid(MessageError::OutOfRange { field: "ds_m" }),
        ),
        (
            pushing_brake,
            PlanReject::Invalid(MessageError::OutOfRange { field: "controls" }),
        ),
        (
            bad_status,
            PlanReject::Invalid(MessageError::InvalidDiscriminant {
                field: "status",
                value: 200,
            }),
        ),
        (good, PlanReject::NotNewer),
        (plan(4, t, 0.0, 3.0, 33, ramp), PlanReject::NotNewer),
        (plan(9, t - MS, 0.0, 3.0, 33, ramp), PlanReject::NotNewer),
        (
            plan(9, t + 2 * MS, 0.0, 3.0, 33, ramp),
            PlanReject::FromFuture,
        ),
    ];
    for (p, why) in &cases {
        assert_eq!(act.set_plan(p, t + MS), Err(*why));
        assert_eq!(act.plan(), Some(&good), "{why:?}");
        let mut out = ActuatorCommand::default();
        act.step(t + MS, None, &mut out);
        assert_eq!(
            (out.delta_rad, out.tau_comb_r_nm, out.plan_seq, out.mode),
            (before.delta_rad, before.tau_comb_r_nm, 5, before.mode),
            "{why:?}"
        );
    }
    assert_eq!(act.stats().plans_rejected, cases.len() as u64);
    assert_eq!(act.stats().plans_accepted, 1);
    // The same seq with a newer state stamp is newer (a restarted controller).
    act.set_plan(&plan(1, t + MS, 0.0, 3.0, 33, ramp), t + MS)
        .unwrap();
}

/// Braking `(decel m/s², rear share)` of a command.
fn braking(out: &ActuatorCommand, veh: &model::Vehicle) -> (f64, f64) {
    let force = -(out.tau_comb_r_nm + out.tau_brake_f_nm) / veh.r_w;
    (
        force / veh.m,
        out.tau_comb_r_nm / (out.tau_comb_r_nm + out.tau_brake_f_nm),
    )
}

#[test]
fn fallback_is_the_safe_stop_engine_off_braking_inside_the_friction_circle() {
    let settings = ActuatorSettings::default();
    let veh = settings.vehicle;
    let mut act = Actuator::new(settings).unwrap();
    // A plan at full throttle, steering 0.05 rad, from the start of the main straight.
    let t = 1_000 * MS;
    act.set_plan(&plan(1, t, 0.0, 3.0, 33, |_| [0.05, 3500.0, 0.0]), t)
        .unwrap();
    let st = state(1, t + 450 * MS, 30.0, 25.0, 1.5, 0.02);
    let mut out = ActuatorCommand::default();
    act.step(t + 450 * MS, Some(&st), &mut out);
    assert_eq!(out.mode(), Ok(CommandMode::Fallback));
    assert_eq!(out.validate(), Ok(()));
    assert_eq!(out.tau_engine_nm, 0.0);
    // 25 m/s far from the next turn (below the braking-speed profile): the base 4 m/s²,
    // split front-heavy (the rear unloads under braking), never more than the circle allows.
    let stop = act.safe_stop();
    assert!(25.0 < stop.profile_at(30.0), "{}", stop.profile_at(30.0));
    let (decel, rear_share) = braking(&out, &veh);
    assert!((decel - 4.0).abs() < 1e-6, "{decel} m/s²");
    assert!(rear_share < veh.a / veh.wheelbase(), "{rear_share}");
    assert_eq!(out.tau_brake_r_nm, out.tau_comb_r_nm);
    // The steering starts at the plan's (no step) and blends to the path follower's, which
    // steers the car (1.5 m left of the line) back to the right.
    assert!(close(out.delta_rad, 0.05), "{}", out.delta_rad);
    let later = t + 1_100 * MS;
    act.step(
        later,
        Some(&state(2, later, 45.0, 25.0, 1.5, 0.02)),
        &mut out,
    );
    assert_eq!(out.mode(), Ok(CommandMode::Fallback));
    assert!(out.delta_rad < 0.0, "{}", out.delta_rad);
    // A wild state is corrected by at most the feedback limit around the feed-forward.
    act.step(
        later + MS,
        Some(&state(3, later + MS, 45.0, 25.0, -30.0, -1.0)),
        &mut out,
    );
    let max = act.settings().safe_stop.steer_feedback_max_rad;
    assert!(
        out.delta_rad > 0.0 && out.delta_rad <= max + 0.02,
        "{}",
        out.delta_rad
    );
}

#[test]
fn past_the_plan_the_safe_stop_steers_for_the_curve_and_brakes_for_it() {
    let (mut act, t) = with_short_straight_plan();
    let veh = act.settings().vehicle;
    let mut out = ActuatorCommand::default();
    // The blend from the plan's steering begins where the plan ends, and takes 0.5 s.
    let now = t + 2_000 * MS;
    act.step(now, Some(&state(1, now, 215.0, 16.5, 0.0, 0.0)), &mut out);
    assert_eq!(out.mode(), Ok(CommandMode::Fallback));
    assert_eq!(out.delta_rad, 0.0, "the plan's last steering");
    // On the safe stop's lateral target, yawing with the path.
    let now = now + 600 * MS;
    let e_t = act.safe_stop().target_at(215.0);
    let mut st = state(2, now, 215.0, 16.5, e_t, 0.0);
    st.yaw_rate_radps = 16.5 * 0.031;
    act.step(now, Some(&st), &mut out);
    // Steady-state steering for the apex's curvature at 16.5 m/s: (L + K_us v²) κ.
    let stop = act.safe_stop();
    let kappa = 0.031;
    let ss = (veh.wheelbase() + stop.understeer_gradient() * 16.5 * 16.5) * kappa;
    assert!(
        (out.delta_rad - ss).abs() < 0.2 * ss,
        "{} vs {ss}",
        out.delta_rad
    );
    // Above the corner's profile the brakes go to what the circle leaves beside the lateral
    // demand (v² κ ≈ 8.4 m/s² of ≈ 9.5), less than on a straight.
    assert!(16.5 > stop.profile_at(215.0), "{}", stop.profile_at(215.0));
    let (decel, _) = braking(&out, &veh);
    assert!(decel > 0.5 && decel < stop.max_decel(0.0), "{decel}");
    // Standstill: held with the brakes.
    act.step(
        now + MS,
        Some(&state(2, now + MS, 215.0, 0.1, 0.0, 0.0)),
        &mut out,
    );
    let (decel, _) = braking(&out, &veh);
    assert!(
        close(decel, act.settings().safe_stop.hold_decel_mps2),
        "{decel}"
    );
    assert_eq!(out.tau_engine_nm, 0.0);
}

#[test]
fn before_any_plan_no_torque_and_straight_steering_with_the_hold() {
    let mut act = actuator();
    let mut out = ActuatorCommand::default();
    act.step(MS, None, &mut out);
    assert_eq!(out.mode(), Ok(CommandMode::NoPlan));
    assert_eq!(out.validate(), Ok(()));
    assert_eq!(
        (out.delta_rad, out.tau_comb_r_nm, out.tau_brake_f_nm),
        (0.0, 0.0, 0.0)
    );
    assert_eq!((out.plan_seq, out.plan_age_ns), (0, u64::MAX));
    act.step(2 * MS, Some(&state(1, MS, 5.0, 20.0, -2.0, 0.05)), &mut out);
    // −(0.01·(−2) + 0.2·0.05) = +0.01 rad.
    assert!(close(out.delta_rad, 0.01), "{}", out.delta_rad);
    assert_eq!(out.tau_engine_nm, 0.0);
    assert_eq!(act.time_in_fallback_ns(2 * MS), 0, "NoPlan is not fallback");
    // Braking before the first plan, if configured.
    let mut braking = Actuator::new(ActuatorSettings {
        no_plan_decel_mps2: 4.0,
        ..ActuatorSettings::default()
    })
    .unwrap();
    braking.step(MS, None, &mut out);
    let veh = braking.settings().vehicle;
    let decel = -(out.tau_comb_r_nm + out.tau_brake_f_nm) / veh.r_w / veh.m;
    assert!(close(decel, 4.0));
}

#[test]
fn runs_as_a_task() {
    let mut act = actuator();
    act.set_plan(&plan(1, 0, 0.0, 3.0, 33, ramp), 0).unwrap();
    let mut out = ActuatorCommand::default();
    let tick = Tick {
        now_ns: MS,
        state: Some(state(1, 0, 6.0, 0.0, 0.0, 0.0)),
    };
    assert_eq!(Task::step(&mut act, &tick, &mut out), Ok(()));
    assert_eq!(out.delta_rad, ramp(2)[0]);
}

#[test]
fn bad_settings_are_refused() {
    assert_eq!(ActuatorSettings::default().validate(), Ok(()));
    let d = ActuatorSettings::default();
    let cases = [
        (
            ActuatorSettings {
                expire_after_ns: d.stale_after_ns,
                ..d
            },
            "expire_after_ns",
        ),
        (
            ActuatorSettings {
                stale_after_ns: 0,
                ..d
            },
            "stale_after_ns",
        ),
        (
            ActuatorSettings {
                fallback_decel_mps2: f64::NAN,
                ..d
            },
            "fallback_decel_mps2",
        ),
        (
            ActuatorSettings {
                fallback_decel_mps2: 20.0,
                ..d
            },
            "fallback_decel_mps2",
        ),
        (
            ActuatorSettings {
                hold_gain_dphi: -0.1,
                ..d
            },
            "hold_gain_dphi",
        ),
        (
            ActuatorSettings {
                safe_stop: actuator_bridge::SafeStopSettings {
                    grip_use: 1.2,
                    ..d.safe_stop
                },
                ..d
            },
            "safe_stop.grip_use",
        ),
        (
            ActuatorSettings {
                safe_stop: actuator_bridge::SafeStopSettings {
                    preview_time_s: 0.0,
                    ..d.safe_stop
                },
                ..d
            },
            "safe_stop.preview_time_s",
        ),
    ];
    for (s, field) in cases {
        assert_eq!(Actuator::new(s).unwrap_err().field, field);
    }
}

#[test]
fn fallback_commands_are_valid_whatever_valid_state_it_is_fed() {
    let mut act = actuator();
    let t = 1_000 * MS;
    act.set_plan(&plan(1, t, 0.0, 3.0, 33, ramp), t).unwrap();
    let mut out = ActuatorCommand::default();
    let mut seq = 0;
    for &x in &[0.0, 1e-300, 1.0, -1.0, 1e6, -1e6, 1e300, -1e300] {
        seq += 1;
        let now = t + (500 + seq) * MS;
        let mut st = state(seq, now, x, x.abs(), x, x);
        st.yaw_rate_radps = x;
        st.sideslip_rad = x;
        st.omega_r_radps = x;
        st.d_fz_n = x;
        act.step(now, Some(&st), &mut out);
        assert_eq!(out.mode(), Ok(CommandMode::Fallback), "{x}");
        assert_eq!(out.validate(), Ok(()), "{x}: {out:?}");
        assert_eq!(out.tau_engine_nm, 0.0, "{x}");
    }
}

/// The plans' feedback gains for the shipped car on the shipped racing line.
fn feedback_gains() -> controller::lqr::GainSchedule {
    let file = controller::reference::ReferenceFile::builtin();
    let reference = file.reference("builtin", 0.5).unwrap();
    let vehicle = VehicleConfig::builtin();
    actuator_bridge::plan_feedback_gains(
        &vehicle.chassis,
        &reference,
        &model::TireSets::builtin().nominal,
    )
    .unwrap()
}

#[test]
fn flagged_plans_are_tracked_with_their_feedback_law_and_others_are_not() {
    use actuator_bridge::feedback::{correction, state_at};
    use shared_types::{plan_flags, state_index as sx};
    let gains = feedback_gains();
    let t = 10_000 * MS;
    let mut p = plan(1, t, 100.0, 3.0, 33, ramp);
    for k in 0..33 {
        p.states[k][sx::OMEGA_R_RADPS] = 25.0 / 0.36;
        p.states[k][sx::E_M] = 0.3;
    }
    // On the plan's states the law adds nothing; off them it adds −K(s) (x − x̄(s)).
    let on = [0.0, 25.0, 0.0, 25.0 / 0.36, 0.0, 0.3, 0.0];
    assert!(
        correction(&gains, &p, 100.5, &on)
            .iter()
            .all(|d| d.abs() < 1e-9)
    );
    let off = [0.0, 25.0, 0.0, 25.0 / 0.36, 0.0, 1.3, 0.0];
    let du = correction(&gains, &p, 100.5, &off);
    let k = gains.gain_at(100.5);
    for (i, d) in du.iter().enumerate() {
        assert!(close(*d, -k[(i, 5)]), "control {i}: {d} vs {}", -k[(i, 5)]);
    }
    assert!(du[control_index::DELTA_RAD].abs() > 1e-3, "{du:?}");
    assert_eq!(state_at(&p, 101.0)[sx::E_M], 0.3);

    // Through the actuator: a flagged plan 1 m off its line steers back, an unflagged one
    // applies its controls alone, and without gains a flag changes nothing.
    let off_line = state(1, t, 100.5, 25.0, 1.3, 0.0);
    let mut out = ActuatorCommand::default();
    let mut commanded = |flags: u8, with_gains: bool| {
        let mut act = actuator();
        if with_gains {
            act.set_plan_feedback(Some(gains.clone()));
        }
        let mut p = p;
        p.flags = flags;
        act.set_plan(&p, t).unwrap();
        act.step(t + MS, Some(&off_line), &mut out);
        (out.delta_rad, control_at(&p, out.s_m))
    };
    let (delta, u) = commanded(plan_flags::FEEDBACK, true);
    let k = gains.gain_at(100.5 + 25.0 * 0.001);
    assert!(
        (delta - (u[0] - k[(0, 5)])).abs() < 1e-9,
        "{delta} vs {}",
        u[0] - k[(0, 5)]
    );
    let (delta, u) = commanded(0, true);
    assert_eq!(delta, u[0]);
    let (delta, u) = commanded(plan_flags::FEEDBACK, false);
    assert_eq!(delta, u[0]);
    // A flag bit nobody defined makes the plan invalid.
    let mut bad = p;
    bad.flags = 0b10;
    assert!(bad.validate().is_err());
}

#[test]
fn with_the_estimator_silent_the_stop_dead_reckons_along_the_path_and_steers_for_the_curve() {
    let (mut act, t) = with_short_straight_plan();
    let veh = act.settings().vehicle;
    let mut out = ActuatorCommand::default();
    // The last state: 30 m/s at s = 120 m, on the straight before turn 1 (apex ≈ 215 m).
    act.step(t, Some(&state(1, t, 120.0, 30.0, 0.0, 0.0)), &mut out);
    // Then nothing. Within the dead-reckoning cap s moves at v; beyond it, at the speed the
    // commanded braking leaves, integrated step by step.
    let (mut s_prev, mut v_hat, mut v_hat_prev) = (out.s_m, 30.0f64, 30.0f64);
    let mut max_delta = 0.0f64;
    for k in 1..=8_000u64 {
        act.step(t + k * MS, None, &mut out);
        let (decel, _) = braking(&out, &veh);
        let ds = out.s_m - s_prev;
        assert!(ds >= 0.0, "s went back at step {k}");
        if k == 100 {
            assert!(close(out.s_m, 120.0 + 30.0 * 0.1), "{}", out.s_m);
        }
        if k > 101 {
            // At most the last speed, and falling at the brakes' deceleration.
            // Between the speeds at the step's ends (the trapezoid of the two).
            assert!(
                ds <= v_hat_prev * 1e-3 + 1e-9 && ds >= v_hat * 1e-3 - 1e-9,
                "step {k}: {ds} m at {v_hat}..{v_hat_prev} m/s"
            );
        }
        v_hat_prev = v_hat;
        if k >= 100 {
            v_hat = (v_hat - decel * 1e-3).max(0.0);
        }
        s_prev = out.s_m;
        if (200.0..230.0).contains(&out.s_m) {
            max_delta = max_delta.max(out.delta_rad);
        }
        assert_eq!(out.validate(), Ok(()));
    }
    assert_eq!(out.mode(), Ok(CommandMode::Fallback));
    // It braked to a stop short of a full lap and steered into turn 1 on the way.
    let stop_s = out.s_m;
    assert!(
        stop_s > 150.0 && stop_s < 300.0,
        "stopped at s = {stop_s} m"
    );
    if stop_s > 210.0 {
        assert!(max_delta > 0.03, "steering in turn 1: {max_delta} rad");
    }
    // A state again: the dead reckoning resets to it.
    let now = t + 8_001 * MS;
    act.step(now, Some(&state(2, now, 140.0, 5.0, 0.0, 0.0)), &mut out);
    assert_eq!(out.s_m, 140.0);
}
