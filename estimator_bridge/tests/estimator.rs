//! The estimator against the plant and against synthetic runs: round trips, the lap unwrap,
//! every rejection class and the load-transfer estimate.

mod common;

use common::{DT_NS, ins_from_car, oval, synthetic, validity};
use estimator_bridge::{
    Estimator, EstimatorSettings, LoadTransferSource, Quantity, Reject, SettingsError,
};
use model::track::{Path, PathSample};
use model::vehicle::{NX, ix};
use shared_types::{InsSample, InsValid, MessageError, RejectReason, StateValidity, VehicleState};

fn estimator(path: Path) -> Estimator {
    Estimator::new(path, EstimatorSettings::default()).unwrap()
}

/// A "racing line" that is not the plant's centerline: the oval's centerline shifted 1.5 m to
/// the left and resampled (an arc-length grid of its own, slightly different curvature).
fn offset_line() -> Path {
    let c = oval();
    let n = 1200;
    let lap = c.length();
    let pts: Vec<(f64, f64)> = (0..n)
        .map(|i| {
            let p = c.pose(i as f64 * lap / n as f64, 1.5);
            (p.x, p.y)
        })
        .collect();
    Path::from_points_periodic(&pts, 0.25).unwrap()
}

#[test]
fn plant_states_round_trip_to_the_path_state() {
    let path = offset_line();
    let mut est = estimator(path.clone());
    // Into turn 1 at 18 m/s on a little throttle: yaw, sideslip, wheel slip and load transfer
    // all non-zero.
    let mut plant = common::plant_at(120.0, 18.0);
    let mut out = VehicleState::default();
    let mut hint: Option<f64> = None;
    let mut compared = 0;
    for k in 0..6000u64 {
        let cmd = common::lane_keeper(
            &plant,
            if plant.frenet().s > 150.0 { 0.09 } else { 0.0 },
            400.0,
            0.0,
        );
        plant.step(&cmd);
        if k % 4 != 0 {
            continue;
        }
        let car = *plant.state();
        let ins = ins_from_car(&car, k / 4 + 1, 1_000_000 * k, InsValid::ALL);
        est.step(&ins, &mut out).unwrap();
        assert_eq!(validity(&out), StateValidity::Valid);
        assert_eq!(out.validate(), Ok(()));
        let expect = car.to_path_state(&path, hint);
        let got = out.to_array();
        for i in 0..NX {
            let d = if i == ix::S {
                path.s_diff(got[i], expect[i])
            } else {
                got[i] - expect[i]
            };
            assert!(d.abs() < 1e-9, "step {k}, state {i}: {got:?} vs {expect:?}");
        }
        assert_eq!(
            (out.ins_stamp_ns, out.ins_seq),
            (ins.header.stamp_ns, ins.header.seq)
        );
        hint = Some(expect[ix::S]);
        compared += 1;
    }
    assert!(plant.status().is_running(), "{:?}", plant.status());
    let x = plant.state();
    assert!(
        x.r.abs() > 0.2 && x.beta.abs() > 1e-3 && x.d_fz.abs() > 10.0,
        "{x:?}"
    );
    assert_eq!(compared, 1500);
    assert_eq!(est.stats().accepted, 1500);
}

#[test]
fn s_unwraps_monotonically_over_two_laps() {
    let path = oval();
    let lap = path.length();
    let mut est = estimator(path.clone());
    let mut out = VehicleState::default();
    let v = 30.0;
    let mut prev = f64::NEG_INFINITY;
    let mut k = 0;
    // From 20 m before the finish line, through it twice, to 2.1 laps.
    let s0 = lap - 20.0;
    loop {
        let (ins, s_true) = synthetic(&path, k, v, s0, 0);
        est.step(&ins, &mut out).unwrap();
        assert!(
            out.s_m > prev,
            "s went back at sample {k}: {} after {prev}",
            out.s_m
        );
        assert!(
            (out.s_m - s_true).abs() < 1e-8,
            "sample {k}: {} vs {s_true}",
            out.s_m
        );
        prev = out.s_m;
        if s_true > 3.1 * lap {
            break;
        }
        k += 1;
    }
    assert_eq!(est.lap(), 3);
    assert!(out.s_m > 3.0 * lap);
}

#[test]
fn a_long_gap_stays_on_the_right_lap() {
    // 12 s without samples at 30 m/s is 360 m, more than half a lap: the shortest difference
    // alone would pick the wrong lap, the prediction does not. The weave's e and Δφ are small,
    // so the prediction is within a few metres.
    let path = oval();
    let mut est = estimator(path.clone());
    let mut out = VehicleState::default();
    let (a, _) = synthetic(&path, 0, 30.0, 10.0, 0);
    est.step(&a, &mut out).unwrap();
    let gap = 3000; // samples of 4 ms
    let (b, s_true) = synthetic(&path, gap, 30.0, 10.0, 0);
    est.step(&b, &mut out).unwrap();
    assert!((out.s_m - s_true).abs() < 1e-8, "{} vs {s_true}", out.s_m);
}

/// A good run on the oval's first straight, warmed up; returns the estimator, the index of
/// the next good sample and the last published state.
fn warmed_up() -> (Estimator, u64, VehicleState) {
    let path = oval();
    let mut est = estimator(path);
    let mut out = VehicleState::default();
    for k in 0..10 {
        let (ins, _) = synthetic(est.path(), k, 30.0, 40.0, 1_000_000_000);
        est.step(&ins, &mut out).unwrap();
    }
    (est, 10, out)
}

/// Feeds `bad`, expects `reject` published as `reason` with the last good numbers, then feeds
/// the next good sample and expects it accepted.
fn rejects_then_recovers(bad: impl Fn(&mut InsSample), reject: Reject, reason: RejectReason) {
    let (mut est, k, good) = warmed_up();
    let (mut ins, _) = synthetic(est.path(), k, 30.0, 40.0, 1_000_000_000);
    bad(&mut ins);
    let mut out = VehicleState::default();
    assert_eq!(est.step(&ins, &mut out), Err(reject));
    assert_eq!(
        validity(&out),
        StateValidity::Rejected(reason),
        "{reject:?}"
    );
    assert_eq!(out.validate(), Ok(()));
    assert_eq!(
        out.to_array(),
        good.to_array(),
        "{reject:?}: numbers repeat the last good"
    );
    assert_eq!(
        (out.ins_stamp_ns, out.ins_seq),
        (good.ins_stamp_ns, good.ins_seq)
    );
    assert_eq!(out.header.seq, good.header.seq + 1);
    assert_eq!(est.stats().last_reject, Some(reject));
    let (next, s_true) = synthetic(est.path(), k + 1, 30.0, 40.0, 1_000_000_000);
    assert_eq!(
        est.step(&next, &mut out),
        Ok(()),
        "{reject:?}: the next good sample"
    );
    assert_eq!(validity(&out), StateValidity::Valid);
    assert!((out.s_m - s_true).abs() < 1e-8);
}

#[test]
fn non_finite_and_incomplete_samples_are_rejected() {
    rejects_then_recovers(
        |i| i.x_m = f64::NAN,
        Reject::Invalid(MessageError::NonFinite { field: "x_m" }),
        RejectReason::NonFinite,
    );
    rejects_then_recovers(
        |i| i.vy_mps = f64::INFINITY,
        Reject::Invalid(MessageError::NonFinite { field: "vy_mps" }),
        RejectReason::NonFinite,
    );
    rejects_then_recovers(
        |i| i.reserved[1] = 7,
        Reject::Invalid(MessageError::ReservedNonZero { field: "reserved" }),
        RejectReason::NonFinite,
    );
    rejects_then_recovers(
        |i| i.valid = InsValid::POSE | InsValid::VELOCITY | InsValid::YAW_RATE,
        Reject::Missing(InsValid::WHEEL_SPEED),
        RejectReason::NonFinite,
    );
}

#[test]
fn out_of_order_and_repeated_samples_are_rejected() {
    let last_stamp = 1_000_000_000 + 9 * DT_NS;
    // Repeated stamp (a duplicate delivery with a new seq).
    rejects_then_recovers(
        |i| i.header.stamp_ns = last_stamp,
        Reject::OutOfOrder,
        RejectReason::OutOfOrder,
    );
    // Older stamp.
    rejects_then_recovers(
        |i| i.header.stamp_ns = last_stamp - 3 * DT_NS,
        Reject::OutOfOrder,
        RejectReason::OutOfOrder,
    );
    // Newer stamp, repeated seq.
    rejects_then_recovers(
        |i| i.header.seq = 10,
        Reject::OutOfOrder,
        RejectReason::OutOfOrder,
    );
}

#[test]
fn jumps_are_rejected() {
    // 0.12 m of travel per sample at 30 m/s; the envelope is ≈ 0.62 m.
    rejects_then_recovers(
        |i| i.y_m += 1.0,
        Reject::Jump(Quantity::Position),
        RejectReason::Jump,
    );
    rejects_then_recovers(
        |i| i.vx_mps += 5.0,
        Reject::Jump(Quantity::Speed),
        RejectReason::Jump,
    );
    rejects_then_recovers(
        |i| i.heading_rad += 0.3,
        Reject::Jump(Quantity::Heading),
        RejectReason::Jump,
    );
}

#[test]
fn absurd_values_are_rejected() {
    rejects_then_recovers(
        |i| i.vx_mps = 150.0,
        Reject::OutOfRange(Quantity::Speed),
        RejectReason::NonFinite,
    );
    rejects_then_recovers(
        |i| {
            let v = i.vx_mps.hypot(i.vy_mps);
            (i.vx_mps, i.vy_mps) = (v * 1.6f64.cos(), v * 1.6f64.sin());
        },
        Reject::OutOfRange(Quantity::Sideslip),
        RejectReason::NonFinite,
    );
    rejects_then_recovers(
        |i| i.yaw_rate_radps = -8.0,
        Reject::OutOfRange(Quantity::YawRate),
        RejectReason::NonFinite,
    );
    rejects_then_recovers(
        |i| i.omega_r_radps = 1000.0,
        Reject::OutOfRange(Quantity::WheelSpeed),
        RejectReason::NonFinite,
    );
    // More load moved to the rear than the front axle carries.
    rejects_then_recovers(
        |i| {
            i.valid = InsValid::ALL;
            i.d_fz_n = 12_000.0;
        },
        Reject::OutOfRange(Quantity::LoadTransfer),
        RejectReason::NonFinite,
    );
}

#[test]
fn far_from_the_path_is_rejected() {
    // The first sample has no jump check: 25 m beside the path is refused on its own.
    let path = oval();
    let mut est = estimator(path.clone());
    let (mut ins, _) = synthetic(&path, 0, 30.0, 40.0, 0);
    ins.y_m -= 25.0;
    let mut out = VehicleState::default();
    assert_eq!(
        est.step(&ins, &mut out),
        Err(Reject::OutOfRange(Quantity::LateralOffset))
    );
    assert_eq!(
        validity(&out),
        StateValidity::Rejected(RejectReason::NonFinite)
    );
    assert_eq!(
        out.to_array(),
        [0.0; NX],
        "zeros before the first good state"
    );
    let (ins, _) = synthetic(&path, 1, 30.0, 40.0, 0);
    assert_eq!(est.step(&ins, &mut out), Ok(()));
}

#[test]
fn slow_cars_are_not_rejected_for_their_sideslip() {
    let path = oval();
    let mut est = estimator(path.clone());
    let (mut ins, _) = synthetic(&path, 0, 0.0, 40.0, 0);
    (ins.vx_mps, ins.vy_mps) = (-0.02, 0.01); // a jittering INS on the grid
    let mut out = VehicleState::default();
    assert_eq!(est.step(&ins, &mut out), Ok(()));
    assert_eq!(out.sideslip_rad, 1.5);
}

#[test]
fn staleness_is_flagged_and_cleared() {
    let (mut est, k, good) = warmed_up();
    let mut out = VehicleState::default();
    let t_good = good.ins_stamp_ns;
    // Nothing arrives: fresh up to the limit, stale just after it.
    assert_eq!(est.check_stale(t_good + 50_000_000, &mut out), Ok(()));
    assert_eq!(out, VehicleState::default(), "untouched while fresh");
    assert_eq!(
        est.check_stale(t_good + 50_000_001, &mut out),
        Err(Reject::Stale)
    );
    assert_eq!(validity(&out), StateValidity::Rejected(RejectReason::Stale));
    assert_eq!(out.to_array(), good.to_array());
    assert_eq!(out.header.stamp_ns, t_good + 50_000_001);
    // A rejected sample later than the limit is published as stale, whatever its own fault.
    let (mut ins, _) = synthetic(est.path(), k + 15, 30.0, 40.0, 1_000_000_000);
    ins.x_m = f64::NAN;
    assert!(matches!(est.step(&ins, &mut out), Err(Reject::Invalid(_))));
    assert_eq!(validity(&out), StateValidity::Rejected(RejectReason::Stale));
    // The next good sample clears it (the jump envelope has grown with the gap).
    let (ins, s_true) = synthetic(est.path(), k + 16, 30.0, 40.0, 1_000_000_000);
    assert_eq!(est.step(&ins, &mut out), Ok(()));
    assert_eq!(validity(&out), StateValidity::Valid);
    assert!((out.s_m - s_true).abs() < 1e-8);
    assert_eq!(est.check_stale(ins.header.stamp_ns + 1, &mut out), Ok(()));
    assert_eq!(est.stats().stale, 2);
}

#[test]
fn before_the_first_sample_the_state_is_stale() {
    let mut est = estimator(oval());
    let mut out = VehicleState::default();
    assert_eq!(est.check_stale(0, &mut out), Err(Reject::Stale));
    assert_eq!(validity(&out), StateValidity::Rejected(RejectReason::Stale));
    assert_eq!(out.validate(), Ok(()));
}

#[test]
fn a_relocalised_ins_is_accepted_once_the_envelope_covers_it() {
    // The INS shifts its whole track 3 m ahead for good: rejected as a jump, accepted once
    // (v + a dt) dt + 0.5 m reaches the travel plus the shift, i.e. after ≈ sqrt(2.5 / 20) s.
    let (mut est, k, _) = warmed_up();
    let mut out = VehicleState::default();
    let mut first_ok = None;
    for j in k..k + 200 {
        let (mut ins, _) = synthetic(est.path(), j, 30.0, 40.0, 1_000_000_000);
        ins.x_m += 3.0; // the first straight heads east
        if est.step(&ins, &mut out).is_ok() {
            first_ok = Some(j - k);
            break;
        }
    }
    let n = first_ok.expect("accepted within 0.8 s") as f64;
    let wait_s = n * DT_NS as f64 * 1e-9;
    assert!((0.3..0.42).contains(&wait_s), "accepted after {wait_s} s");
}

#[test]
fn reset_accepts_a_restarted_ins_and_keeps_the_lap() {
    let path = oval();
    let lap = path.length();
    let mut est = estimator(path.clone());
    let mut out = VehicleState::default();
    for k in 0..900 {
        let (ins, _) = synthetic(&path, k, 30.0, 560.0, 0);
        est.step(&ins, &mut out).unwrap();
    }
    assert_eq!(est.lap(), 1);
    // The INS restarts: seq back at 1.
    let (mut ins, s_true) = synthetic(&path, 900, 30.0, 560.0, 0);
    ins.header.seq = 1;
    assert_eq!(est.step(&ins, &mut out), Err(Reject::OutOfOrder));
    est.reset();
    assert_eq!(est.step(&ins, &mut out), Ok(()));
    assert!((out.s_m - s_true).abs() < 1e-8 && out.s_m > lap);
}

#[test]
fn load_transfer_estimate_follows_the_plant() {
    let path = oval();
    let settings = EstimatorSettings {
        load_transfer: LoadTransferSource::Estimate,
        ..EstimatorSettings::default()
    };
    let mut est = Estimator::new(path, settings).unwrap();
    // On the first straight: throttle, then braking on both axles.
    let mut plant = common::plant_at(5.0, 25.0);
    let mut out = VehicleState::default();
    let (mut max_err, mut max_dfz) = (0.0f64, 0.0f64);
    for k in 0..3000u64 {
        let (tau_r, tau_f) = if k < 1500 {
            (2000.0, 0.0)
        } else {
            (-1200.0, -1800.0)
        };
        let cmd = common::lane_keeper(&plant, 0.0, tau_r, tau_f);
        plant.step(&cmd);
        if k % 4 != 0 {
            continue;
        }
        let car = *plant.state();
        // The INS does not vouch for load transfer, and even if it did the setting ignores it.
        let ins = ins_from_car(&car, k / 4 + 1, 1_000_000 * k, InsValid::ALL);
        est.step(&ins, &mut out).unwrap();
        max_dfz = max_dfz.max(car.d_fz.abs());
        // After the lag has settled from the 0 N start (the torque step at 1.5 s included).
        if k >= 300 {
            max_err = max_err.max((out.d_fz_n - car.d_fz).abs());
        }
    }
    assert!(
        max_dfz > 800.0,
        "load transfer too small to test: {max_dfz} N"
    );
    assert!(
        max_err < 0.002 * max_dfz,
        "estimate off by {max_err} N of {max_dfz} N"
    );
}

#[test]
fn load_transfer_sources() {
    let path = oval();
    let (mut ins, _) = synthetic(&path, 0, 30.0, 40.0, 0);
    ins.valid = InsValid::ALL;
    ins.d_fz_n = 321.0;
    let mut out = VehicleState::default();
    for (source, expect) in [
        (LoadTransferSource::PreferIns, 321.0),
        (LoadTransferSource::Estimate, 0.0),
        (LoadTransferSource::Zero, 0.0),
    ] {
        let settings = EstimatorSettings {
            load_transfer: source,
            ..EstimatorSettings::default()
        };
        let mut est = Estimator::new(path.clone(), settings).unwrap();
        est.step(&ins, &mut out).unwrap();
        assert_eq!(out.d_fz_n, expect, "{source:?}");
    }
}

#[test]
fn bad_settings_are_refused() {
    assert_eq!(EstimatorSettings::default().validate(), Ok(()));
    let bad = [
        (
            EstimatorSettings {
                stale_after_ns: 0,
                ..EstimatorSettings::default()
            },
            "stale_after_ns",
        ),
        (
            EstimatorSettings {
                max_speed_mps: f64::NAN,
                ..EstimatorSettings::default()
            },
            "max_speed_mps",
        ),
        (
            EstimatorSettings {
                max_sideslip_rad: 3.2,
                ..EstimatorSettings::default()
            },
            "max_sideslip_rad",
        ),
        (
            EstimatorSettings {
                jump_margin_m: -1.0,
                ..EstimatorSettings::default()
            },
            "jump_margin_m",
        ),
    ];
    for (s, field) in bad {
        let e: SettingsError = Estimator::new(oval(), s).unwrap_err();
        assert_eq!(e.field, field);
    }
}

#[test]
fn path_from_samples_works_as_a_reference() {
    // The reference file hands the estimator a `Path::from_samples`; a coarse one works too.
    let c = oval();
    let n = 600;
    let lap = c.length();
    let samples: Vec<PathSample> = (0..n)
        .map(|i| {
            let s = i as f64 * lap / n as f64;
            let (x, y) = c.point(s);
            PathSample {
                x,
                y,
                psi: c.heading(s),
                kappa: c.kappa(s),
            }
        })
        .collect();
    let path = Path::from_samples(lap, &samples).unwrap();
    let mut est = estimator(path.clone());
    let mut out = VehicleState::default();
    for k in 0..300 {
        let (ins, s_true) = synthetic(&c, k, 30.0, 580.0, 0);
        est.step(&ins, &mut out).unwrap();
        assert!((out.s_m - s_true).abs() < 1e-3, "{} vs {s_true}", out.s_m);
    }
}
