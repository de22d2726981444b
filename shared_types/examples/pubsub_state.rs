//! One publisher and one subscriber of `VehicleState` over an iceoryx2 inter-process service.
//!
//! ```sh
//! cargo run -p shared_types --example pubsub_state            # both, in one process
//! cargo run -p shared_types --example pubsub_state -- sub     # terminal 1
//! cargo run -p shared_types --example pubsub_state -- pub     # terminal 2
//! ```
//!
//! The publisher sends 50 states at 100 Hz; the subscriber prints what it receives, validates
//! each copy, and stops after the 50th or after 3 s of silence. Real ramp processes wake up on an
//! iceoryx2 event (a `Listener`) rather than polling as the subscriber does here.

use core::time::Duration;

use iceoryx2::prelude::*;
use shared_types::rt::{now_ns, sleep_until_ns};
use shared_types::{Header, ServiceNames, Source, StateValidity, VehicleState};

const COUNT: u64 = 50;
const PERIOD_NS: u64 = 10_000_000;

type Error = Box<dyn core::error::Error>;

type StateService =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, VehicleState, ()>;

fn open_service(node: &Node<ipc::Service>) -> Result<StateService, Error> {
    let names = ServiceNames::with_prefix("ramp-example")?;
    // The same limits in every process (`ServiceLimits::RAMP`), whichever creates the service.
    Ok(names.open_or_create::<VehicleState, _>(node)?)
}

fn node(name: &str) -> Result<Node<ipc::Service>, Error> {
    Ok(NodeBuilder::new()
        .name(&NodeName::new(name)?)
        .create::<ipc::Service>()?)
}

fn publish() -> Result<(), Error> {
    let node = node("example_state_publisher")?;
    let service = open_service(&node)?;
    let publisher = service.publisher_builder().create()?;

    let mut deadline = now_ns();
    for seq in 1..=COUNT {
        deadline += PERIOD_NS;
        sleep_until_ns(deadline)?;
        let stamp = now_ns();
        let state = VehicleState {
            header: Header::new(Source::Harness, seq, stamp),
            yaw_rate_radps: 0.1,
            speed_mps: 20.0,
            sideslip_rad: 0.0,
            omega_r_radps: 20.0 / 0.36,
            d_fz_n: 0.0,
            e_m: 0.0,
            dphi_rad: 0.0,
            s_m: 0.2 * seq as f64,
            ins_stamp_ns: stamp,
            ins_seq: seq,
            validity: StateValidity::Valid.into(),
            reserved: [0; 7],
        };
        // Loan shared memory, write the value into it, send: no copy through the heap.
        let sample = publisher.loan_uninit()?;
        let receivers = sample.write_payload(state).send()?;
        println!("sent seq {seq} to {receivers} subscriber(s)");
    }
    Ok(())
}

fn subscribe() -> Result<(), Error> {
    let node = node("example_state_subscriber")?;
    let service = open_service(&node)?;
    let subscriber = service.subscriber_builder().buffer_size(4).create()?;

    let mut last_heard = now_ns();
    let mut received = 0;
    while received < COUNT && now_ns() - last_heard < 3_000_000_000 {
        while let Some(sample) = subscriber.receive()? {
            // Copy out of shared memory first, then validate the copy.
            let state: VehicleState = *sample;
            drop(sample);
            last_heard = now_ns();
            received += 1;
            match state.validate() {
                Ok(()) => println!(
                    "received seq {} s = {:.1} m, latency {} us",
                    state.header.seq,
                    state.s_m,
                    (last_heard - state.header.stamp_ns) / 1000
                ),
                Err(e) => println!("rejected a state: {e}"),
            }
        }
        if node.wait(Duration::from_millis(1)).is_err() {
            break; // SIGINT / SIGTERM
        }
    }
    println!("subscriber: {received} state(s) received");
    Ok(())
}

fn main() -> Result<(), Error> {
    match std::env::args().nth(1).as_deref() {
        Some("pub") => publish(),
        Some("sub") => subscribe(),
        None | Some("both") => {
            // The subscriber runs on its own thread with its own node, as it would in its own
            // process; give it a moment to connect before the first sample.
            let sub = std::thread::spawn(|| subscribe().map_err(|e| e.to_string()));
            std::thread::sleep(Duration::from_millis(100));
            publish()?;
            sub.join().expect("subscriber thread panicked")?;
            Ok(())
        }
        Some(other) => Err(format!("unknown mode {other:?}: use pub, sub or both").into()),
    }
}
