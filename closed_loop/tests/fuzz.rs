//! Property tests (proptest, a few hundred cases each, well under 10 s): message validation,
//! the estimator and the actuator never panic on arbitrary field values, non-finite or
//! out-of-range values are always rejected, and the actuator's commands stay valid; the TOML
//! configuration loaders and the fault-plan parser return `Ok` or a clear `Err` on arbitrary
//! and mutated text, never a panic.

use closed_loop::FaultPlan;
use estimator_bridge::{Estimator, EstimatorSettings};
use model::{TireSets, VehicleConfig};
use proptest::prelude::*;
use shared_types::{Header, InsSample, InsValid, Source, StateValidity, VehicleState};

const VEHICLE_TOML: &str = include_str!("../../config/vehicle.toml");
const TIRES_TOML: &str = include_str!("../../config/tires.toml");

/// Any f64, with the special values (NaN, ±inf, ±0, huge) much more likely than uniform bits.
fn any_f64() -> impl Strategy<Value = f64> {
    prop_oneof![
        3 => -1e3..1e3f64,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(f64::NEG_INFINITY),
        1 => Just(-0.0),
        1 => any::<u64>().prop_map(f64::from_bits),
    ]
}

fn state_from(v: &[f64; 8], validity: u8, reserved: u8, seq: u64) -> VehicleState {
    let mut s = VehicleState {
        header: Header::new(Source::Estimator, seq, seq.wrapping_mul(1000)),
        validity,
        ..VehicleState::default()
    };
    s.set_from_array(v);
    s.reserved[0] = reserved;
    s
}

fn sample_from(v: &[f64; 8], bits: u32, seq: u64, stamp: u64) -> InsSample {
    InsSample {
        header: Header::new(Source::Ins, seq, stamp),
        x_m: v[0],
        y_m: v[1],
        heading_rad: v[2],
        vx_mps: v[3],
        vy_mps: v[4],
        yaw_rate_radps: v[5],
        omega_r_radps: v[6],
        d_fz_n: v[7],
        valid: InsValid { bits },
        reserved: [0; 4],
    }
}

/// Replace the `k`-th number-looking token of `text` with `with`.
fn replace_number(text: &str, k: usize, with: &str) -> String {
    let mut out = String::with_capacity(text.len() + with.len());
    let mut seen = 0;
    let mut rest = text;
    while let Some(i) = rest.find(" = ") {
        let (head, tail) = rest.split_at(i + 3);
        out.push_str(head);
        let end = tail
            .find(|c: char| !(c.is_ascii_digit() || "+-.eE".contains(c)))
            .unwrap_or(tail.len());
        if end > 0 && seen == k {
            out.push_str(with);
            out.push_str(&tail[end..]);
            return out;
        }
        seen += usize::from(end > 0);
        rest = tail;
    }
    out.push_str(rest);
    out
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn state_validation_rejects_every_non_finite_or_negative_speed(
        v in prop::array::uniform8(any_f64()),
        validity in any::<u8>(),
        reserved in prop_oneof![3 => Just(0u8), 1 => any::<u8>()],
        seq in any::<u64>(),
    ) {
        let s = state_from(&v, validity, reserved, seq);
        let ok = s.validate().is_ok();
        let should = v.iter().all(|x| x.is_finite())
            && v[1] >= 0.0
            && StateValidity::try_from(validity).is_ok()
            && reserved == 0;
        prop_assert_eq!(ok, should, "{:?}", s);
    }

    #[test]
    fn ins_validation_rejects_non_finite_and_the_estimator_never_panics(
        samples in prop::collection::vec(
            (prop::array::uniform8(any_f64()), any::<u32>(), 0u64..5, 0u64..20_000_000),
            1..40,
        ),
    ) {
        let vehicle = VehicleConfig::builtin();
        let path = controller::reference::ReferenceFile::builtin()
            .path("builtin")
            .unwrap();
        let mut est = Estimator::new(path, EstimatorSettings::for_vehicle(&vehicle.chassis)).unwrap();
        let mut out = VehicleState::default();
        let (mut seq, mut stamp) = (0u64, 0u64);
        for (v, bits, dseq, dstamp) in samples {
            seq += dseq;
            stamp += dstamp;
            let sample = sample_from(&v, bits, seq, stamp);
            let finite = v.iter().all(|x| x.is_finite());
            if !finite {
                prop_assert!(sample.validate().is_err());
            }
            let accepted = est.step(&sample, &mut out).is_ok();
            if !finite {
                prop_assert!(!accepted, "non-finite sample accepted: {:?}", sample);
            }
            // Whatever came in, the state written is a valid message.
            prop_assert!(out.validate().is_ok(), "{:?}", out);
            prop_assert_eq!(accepted, out.validity == StateValidity::Valid.as_u8());
        }
    }

    #[test]
    fn the_actuator_commands_a_valid_message_whatever_states_it_is_fed(
        states in prop::collection::vec(
            (prop::array::uniform8(any_f64()), 0u8..4, any::<u64>()),
            1..40,
        ),
    ) {
        let mut act = actuator_bridge::Actuator::new(
            actuator_bridge::ActuatorSettings::default(),
        )
        .unwrap();
        let mut out = shared_types::ActuatorCommand::default();
        for (k, (v, validity, stamp)) in states.into_iter().enumerate() {
            let mut st = state_from(&v, validity, 0, k as u64 + 1);
            st.ins_stamp_ns = stamp;
            act.step(k as u64 * 1_000_000, Some(&st), &mut out);
            prop_assert!(out.validate().is_ok(), "{:?} from {:?}", out, st);
        }
    }

    #[test]
    fn config_loaders_never_panic_on_arbitrary_text(text in "\\PC{0,200}") {
        let _ = VehicleConfig::from_toml("fuzz", &text);
        let _ = TireSets::from_toml("fuzz", &text);
        let _ = FaultPlan::from_toml(&text);
    }

    #[test]
    fn config_loaders_reject_bad_numbers_and_survive_mutations(
        k in 0usize..40,
        bad in prop_oneof![
            Just("nan".to_owned()),
            Just("inf".to_owned()),
            Just("-inf".to_owned()),
            Just("-1.0".to_owned()),
            Just("0.0".to_owned()),
            Just("1e400".to_owned()),
            "[0-9eE.+-]{1,8}",
        ],
        cut in 0usize..2000,
        junk in "\\PC{0,8}",
    ) {
        // A number replaced: Ok only if the value is still valid.
        for (text, load) in [
            (VEHICLE_TOML, (|t: &str| VehicleConfig::from_toml("fuzz", t).map(|_| ())) as fn(&str) -> _),
            (TIRES_TOML, |t: &str| TireSets::from_toml("fuzz", t).map(|_| ())),
        ] {
            let mutated = replace_number(text, k, &bad);
            let result = load(&mutated);
            // Every number in both files is a positive quantity or a range bound: a
            // non-finite one is always refused.
            if matches!(bad.as_str(), "nan" | "inf" | "-inf") && mutated != text {
                prop_assert!(result.is_err(), "accepted {} at number {}", bad, k);
            }
            if let Err(e) = &result {
                prop_assert!(!e.to_string().is_empty());
            }
            // Text cut and spliced with junk anywhere (on char boundaries).
            let mut at = cut.min(text.len());
            while !text.is_char_boundary(at) {
                at -= 1;
            }
            let mut end = (at + 3).min(text.len());
            while !text.is_char_boundary(end) {
                end += 1;
            }
            let spliced = format!("{}{junk}{}", &text[..at], &text[end..]);
            let _ = load(&spliced);
        }
    }
}

#[test]
fn the_number_mutation_reaches_the_validators() {
    let mutated = replace_number(VEHICLE_TOML, 0, "nan");
    assert_ne!(mutated, VEHICLE_TOML);
    let e = VehicleConfig::from_toml("fuzz", &mutated).unwrap_err();
    assert!(e.to_string().contains("mass_kg"), "{e}");
    let mutated = replace_number(TIRES_TOML, 0, "-inf");
    assert_ne!(mutated, TIRES_TOML);
    assert!(TireSets::from_toml("fuzz", &mutated).is_err());
}
