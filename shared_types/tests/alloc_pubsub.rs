//! Pins how many heap allocations iceoryx2 0.10 makes per publish and per receive once the
//! ports are connected and warmed up, with a counting global allocator. Counts are per thread,
//! so tests running in parallel in this binary do not disturb each other.
//!
//! Measured on iceoryx2 0.10.0 (see the constants): if an upgrade changes them, this test says
//! so, and the no-allocation claims of the loops that publish and receive must be re-checked.

mod common;

use iceoryx2::config::Config;
use iceoryx2::prelude::*;
use shared_types::{Message, Plan, ServiceNames, VehicleState};

/// Allocations (alloc, alloc_zeroed, realloc) of the current thread.
#[global_allocator]
static GLOBAL: alloc_counter::Counting = alloc_counter::Counting;

/// Allocations made so far on this thread.
fn allocations() -> u64 {
    alloc_counter::so_far() as u64
}

/// Allocations made by `f`.
fn count<R>(f: impl FnOnce() -> R) -> (u64, R) {
    let before = allocations();
    let r = f();
    (allocations() - before, r)
}

// Measured allocations per operation after warm-up, iceoryx2 0.10.0, `ipc::Service`.
//
// Every loan allocates one small block (48 bytes: the `Rc` of the sample's
// `ChunkMutInnerSharedState`, `iceoryx2/src/port/details/chunk_mut_shared_state.rs`), freed
// when the sample is sent or dropped; `send_copy` loans internally. Upstream tracks this as
// "Introduce `Rc` with custom allocator" (eclipse-iceoryx/iceoryx2#101). Receiving allocates
// nothing.

/// `publisher.loan_uninit()`.
const PER_LOAN_UNINIT: u64 = 1;
const _: () = assert!(PER_LOAN_UNINIT == shared_types::rt::IPC_ALLOCATIONS_PER_LOAN);
/// `sample.write_payload(msg).send()` on a loaned sample.
const PER_WRITE_SEND: u64 = 0;
/// `publisher.send_copy(msg)` (a loan plus a send).
const PER_SEND_COPY: u64 = 1;
/// `subscriber.receive()` returning a sample, copying the payload out and dropping the sample.
const PER_RECEIVE: u64 = 0;
/// `subscriber.receive()` returning `None`.
const PER_EMPTY_RECEIVE: u64 = 0;

const WARM_UP: usize = 10;
const MEASURED: u64 = 1000;

fn node(name: &str) -> Node<ipc::Service> {
    let mut config = Config::default();
    config.global.prefix = FileName::new(b"ramp_test_").unwrap();
    NodeBuilder::new()
        .name(&NodeName::new(name).unwrap())
        .config(&config)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .unwrap()
}

fn measure<M: Message + PartialEq>(test: &str, msg: M) {
    let names =
        ServiceNames::with_prefix(&format!("ramp-test/{}/{test}", std::process::id())).unwrap();
    let pub_node = node("alloc_pub");
    let sub_node = node("alloc_sub");
    let service = names.open_or_create::<M, _>(&pub_node).unwrap();
    let publisher = service.publisher_builder().create().unwrap();
    let sub_service = names.open_or_create::<M, _>(&sub_node).unwrap();
    let subscriber = sub_service.subscriber_builder().create().unwrap();

    let receive_one = || {
        let sample = subscriber.receive().unwrap().expect("a sample");
        let got: M = *sample;
        drop(sample);
        got
    };

    // Warm-up: connections are set up lazily on the first send / receive.
    for _ in 0..WARM_UP {
        publisher.send_copy(msg).unwrap();
        receive_one();
        let sample = publisher.loan_uninit().unwrap();
        sample.write_payload(msg).send().unwrap();
        receive_one();
        assert!(subscriber.receive().unwrap().is_none());
    }

    let (mut send_copy, mut loan, mut send, mut recv, mut empty, mut validate) = (0, 0, 0, 0, 0, 0);
    for _ in 0..MEASURED {
        let (n, delivered) = count(|| publisher.send_copy(msg).unwrap());
        assert_eq!(delivered, 1);
        send_copy += n;
        let (n, got) = count(receive_one);
        recv += n;
        assert_eq!(got, msg);

        let (n, sample) = count(|| publisher.loan_uninit().unwrap());
        loan += n;
        let (n, delivered) = count(|| sample.write_payload(msg).send().unwrap());
        assert_eq!(delivered, 1);
        send += n;
        let (n, got) = count(receive_one);
        recv += n;
        let (n, ok) = count(|| got.validate());
        validate += n;
        assert_eq!(ok, Ok(()));

        let (n, none) = count(|| subscriber.receive().unwrap().is_none());
        assert!(none);
        empty += n;
    }
    println!(
        "{test}: per send_copy {}, per loan_uninit {}, per write_payload+send {}, \
         per receive {}, per empty receive {} (over {MEASURED} iterations)",
        send_copy as f64 / MEASURED as f64,
        loan as f64 / MEASURED as f64,
        send as f64 / MEASURED as f64,
        recv as f64 / (2 * MEASURED) as f64,
        empty as f64 / MEASURED as f64,
    );
    assert_eq!(send_copy, PER_SEND_COPY * MEASURED, "send_copy");
    assert_eq!(loan, PER_LOAN_UNINIT * MEASURED, "loan_uninit");
    assert_eq!(send, PER_WRITE_SEND * MEASURED, "write_payload+send");
    assert_eq!(recv, PER_RECEIVE * 2 * MEASURED, "receive");
    assert_eq!(empty, PER_EMPTY_RECEIVE * MEASURED, "empty receive");
    assert_eq!(validate, 0, "validate");
}

#[test]
fn vehicle_state_pubsub_allocations() {
    measure::<VehicleState>("alloc-state", common::state(1));
}

#[test]
fn plan_pubsub_allocations() {
    measure::<Plan>("alloc-plan", common::plan(1));
}

#[test]
fn clock_does_not_allocate() {
    let (n, _) = count(|| {
        let mut t = 0;
        for _ in 0..1000 {
            t = shared_types::rt::now_ns().max(t);
        }
        t
    });
    assert_eq!(n, 0);
}

#[test]
fn counter_counts() {
    let (n, v) = count(|| vec![1u8; 100]);
    assert_eq!((n, v.len()), (1, 100));
}
