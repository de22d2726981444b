//! Every message type through a real iceoryx2 inter-process (`ipc`) publish–subscribe service,
//! in one process: publisher and subscriber live on different nodes, as they would in different
//! processes. Each test uses its own service prefix (pid + test name) so parallel tests and a
//! running stack never share a service, and a resource prefix of its own for the files in
//! `/dev/shm` and `/tmp/iceoryx2`.

mod common;

use iceoryx2::config::Config;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::publish_subscribe::{
    PublishSubscribeOpenError, PublishSubscribeOpenOrCreateError,
};
use shared_types::{
    ActuatorCommand, Health, InsSample, Message, MessageError, Plan, ServiceLimits, ServiceNames,
    VehicleState,
};

fn test_config() -> Config {
    let mut config = Config::default();
    config.global.prefix = FileName::new(b"ramp_test_").unwrap();
    config
}

fn node(name: &str) -> Node<ipc::Service> {
    NodeBuilder::new()
        .name(&NodeName::new(name).unwrap())
        .config(&test_config())
        // Tests must not install SIGINT/SIGTERM handlers behind the harness's back.
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .unwrap()
}

fn names(test: &str) -> ServiceNames {
    ServiceNames::with_prefix(&format!("ramp-test/{}/{test}", std::process::id())).unwrap()
}

/// Sends `msgs` three ways (`send_copy`, `loan_uninit` + `write_payload`, `loan_uninit` +
/// in-place write), receives them on another node, and checks order, content and validity.
fn round_trip<M: Message + PartialEq>(test: &str, msgs: [M; 3]) {
    let names = names(test);
    let pub_node = node("pub");
    let sub_node = node("sub");

    let service = pub_node
        .service_builder(names.get(M::SERVICE))
        .publish_subscribe::<M>()
        .subscriber_max_buffer_size(8)
        .max_publishers(ServiceLimits::for_kind(M::SERVICE).max_publishers)
        .max_subscribers(8)
        .max_nodes(16)
        .create()
        .unwrap();
    let publisher = service.publisher_builder().create().unwrap();

    // The other side opens through the shared helper, as every ramp process does.
    let sub_service = names.open_or_create::<M, _>(&sub_node).unwrap();
    let subscriber = sub_service
        .subscriber_builder()
        .buffer_size(4)
        .create()
        .unwrap();

    assert_eq!(publisher.send_copy(msgs[0]).unwrap(), 1);

    let sample = publisher.loan_uninit().unwrap();
    assert_eq!(sample.write_payload(msgs[1]).send().unwrap(), 1);

    let mut sample = publisher.loan_uninit().unwrap();
    sample.payload_mut().write(msgs[2]);
    // SAFETY: the payload was fully written on the line above.
    let sample = unsafe { sample.assume_init() };
    assert_eq!(sample.send().unwrap(), 1);

    let mut received = Vec::new();
    while let Some(sample) = subscriber.receive().unwrap() {
        // Copy out of shared memory first, then validate the copy.
        let msg: M = *sample;
        drop(sample);
        assert_eq!(msg.validate(), Ok(()));
        received.push(msg);
    }
    assert_eq!(received.len(), 3);
    for (got, sent) in received.iter().zip(&msgs) {
        assert_eq!(got, sent);
    }
    assert!(subscriber.receive().unwrap().is_none());
}

#[test]
fn ins_sample_round_trip() {
    round_trip::<InsSample>("ins", [1, 2, 3].map(common::ins));
}

#[test]
fn vehicle_state_round_trip() {
    round_trip::<VehicleState>("state", [1, 2, 3].map(common::state));
}

#[test]
fn plan_round_trip() {
    round_trip::<Plan>("plan", [1, 2, 3].map(common::plan));
}

#[test]
fn actuator_command_round_trip() {
    round_trip::<ActuatorCommand>("command", [1, 2, 3].map(common::command));
}

#[test]
fn health_round_trip() {
    round_trip::<Health>("health", [1, 2, 3].map(common::health));
}

/// iceoryx2 checks the type name, size and alignment when a service is opened: a process built
/// with another message type cannot connect.
#[test]
fn opening_with_another_type_fails() {
    let names = names("mismatch");
    let node = node("mismatch");
    let _service = node
        .service_builder(&names.state)
        .publish_subscribe::<VehicleState>()
        .create()
        .unwrap();
    let err = node
        .service_builder(&names.state)
        .publish_subscribe::<ActuatorCommand>()
        .open()
        .unwrap_err();
    assert_eq!(err, PublishSubscribeOpenError::IncompatibleTypes);
}

/// A corrupt enum byte crosses shared memory as a byte (no UB), and the receiver rejects it.
#[test]
fn garbage_discriminant_is_rejected_after_transport() {
    let names = names("garbage");
    let node = node("garbage");
    let service = node
        .service_builder(&names.plan)
        .publish_subscribe::<Plan>()
        .create()
        .unwrap();
    let subscriber = service.subscriber_builder().create().unwrap();
    let publisher = service.publisher_builder().create().unwrap();

    let mut plan = common::plan(9);
    plan.status = 0xee;
    publisher.send_copy(plan).unwrap();

    let msg: Plan = *subscriber.receive().unwrap().unwrap();
    assert_eq!(
        msg.validate(),
        Err(MessageError::InvalidDiscriminant {
            field: "status",
            value: 0xee
        })
    );
}

/// A service created by one process with smaller limits cannot be opened by a process asking
/// for [`ServiceLimits::RAMP`]: the reason every process opens through the shared helper.
#[test]
fn limits_must_agree() {
    let names = names("limits");
    let node = node("limits");
    let _small = node
        .service_builder(&names.health)
        .publish_subscribe::<Health>()
        .max_publishers(ServiceLimits::HEALTH.max_publishers)
        .max_subscribers(1)
        .create()
        .unwrap();
    let err = names.open_or_create::<Health, _>(&node).unwrap_err();
    assert_eq!(
        err,
        PublishSubscribeOpenOrCreateError::PublishSubscribeOpenError(
            PublishSubscribeOpenError::DoesNotSupportRequestedAmountOfSubscribers
        )
    );

    // Created through the helper, it opens through the helper again.
    let names = self::names("limits-ok");
    let first = names.open_or_create::<Health, _>(&node).unwrap();
    let second = names.open_or_create::<Health, _>(&node).unwrap();
    assert_eq!(first.name(), second.name());
    assert_eq!(ServiceLimits::RAMP.max_subscribers, 8);
    // Every process publishes health.
    assert_eq!(ServiceLimits::HEALTH.max_publishers, 8);
    assert_eq!(
        ServiceLimits::for_kind(shared_types::ServiceKind::Plan),
        ServiceLimits::RAMP
    );
}
