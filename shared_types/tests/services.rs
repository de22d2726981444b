//! Service names: defaults, prefixes, and the `[services]` TOML table.

use shared_types::{DEFAULT_SERVICE_PREFIX, ServiceKind, ServiceNames, ServiceNamesError};

#[derive(Debug, serde::Deserialize)]
struct Config {
    #[serde(default)]
    services: ServiceNames,
}

fn names(n: &ServiceNames) -> [&str; 5] {
    ServiceKind::ALL.map(|k| n.get(k).as_str())
}

#[test]
fn default_names_carry_prefix_and_version() {
    assert_eq!(DEFAULT_SERVICE_PREFIX, "ramp");
    let n = ServiceNames::default();
    assert_eq!(
        names(&n),
        [
            "ramp/v1/ins",
            "ramp/v1/state",
            "ramp/v1/plan",
            "ramp/v1/command",
            "ramp/v1/health"
        ]
    );
    assert_eq!(n.state.as_str(), "ramp/v1/state");
}

#[test]
fn custom_prefix() {
    let n = ServiceNames::with_prefix("test-42/stack.a").unwrap();
    assert_eq!(n.plan.as_str(), "test-42/stack.a/v1/plan");
}

#[test]
fn bad_prefixes_are_refused() {
    let cases = [
        ("", ServiceNamesError::EmptyPrefix),
        ("ramp stack", ServiceNamesError::InvalidCharacter),
        ("ramp\0", ServiceNamesError::InvalidCharacter),
        ("rämp", ServiceNamesError::InvalidCharacter),
        ("/ramp", ServiceNamesError::MisplacedSlash),
        ("ramp/", ServiceNamesError::MisplacedSlash),
        ("ramp//a", ServiceNamesError::MisplacedSlash),
    ];
    for (prefix, err) in cases {
        assert_eq!(ServiceNames::with_prefix(prefix), Err(err), "{prefix:?}");
    }
    let long = "a".repeat(250);
    assert_eq!(
        ServiceNames::with_prefix(&long),
        Err(ServiceNamesError::TooLong)
    );
    assert!(ServiceNamesError::TooLong.to_string().contains("too long"));
}

#[test]
fn toml_services_table() {
    let c: Config = toml::from_str("[services]\nprefix = \"bench\"\n").unwrap();
    assert_eq!(c.services.command.as_str(), "bench/v1/command");

    // An empty table and a missing table both give the defaults.
    let c: Config = toml::from_str("[services]\n").unwrap();
    assert_eq!(c.services, ServiceNames::default());
    let c: Config = toml::from_str("").unwrap();
    assert_eq!(c.services, ServiceNames::default());

    // Typos and bad prefixes are errors, with a message that says why.
    let e = toml::from_str::<Config>("[services]\nprefx = \"x\"\n").unwrap_err();
    assert!(e.to_string().contains("prefx"), "{e}");
    let e = toml::from_str::<Config>("[services]\nprefix = \"/x\"\n").unwrap_err();
    assert!(e.to_string().contains("MisplacedSlash"), "{e}");
}
