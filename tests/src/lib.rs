//! Cross-crate integration tests live in `tests/tests/`. This library holds what several of
//! them share.

use std::path::PathBuf;
use std::process::Command;
use std::sync::OnceLock;

/// The process binaries of the real-time stack.
pub const STACK_BINARIES: [&str; 4] = [
    "plant_sim",
    "estimator_bridge",
    "controller",
    "actuator_bridge",
];

/// Builds the four process binaries with the profile of the running test (cargo builds only
/// the binaries of the package under test) and returns their directory, `target/<profile>/`.
/// Runs `cargo build` once per test binary.
///
/// # Panics
///
/// If cargo fails: the test cannot run without the binaries.
pub fn stack_bin_dir() -> PathBuf {
    static DIR: OnceLock<PathBuf> = OnceLock::new();
    DIR.get_or_init(|| {
        let exe = std::env::current_exe().expect("the test executable");
        // target/<profile>/deps/<test> -> target/<profile>
        let dir = exe
            .parent()
            .and_then(|d| d.parent())
            .expect("target/<profile>/deps")
            .to_owned();
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".to_owned());
        let mut cmd = Command::new(cargo);
        cmd.args(["build", "--quiet"]);
        for b in ["plant", "estimator_bridge", "controller", "actuator_bridge"] {
            cmd.args(["-p", b]);
        }
        if !cfg!(debug_assertions) {
            cmd.arg("--release");
        }
        // Drop what cargo sets for the test process itself (package name, manifest, ...): the
        // inner build would see a changed environment and rebuild.
        for (key, _) in std::env::vars_os() {
            let k = key.to_string_lossy();
            if k.starts_with("CARGO_PKG_")
                || k.starts_with("CARGO_MANIFEST_")
                || k.starts_with("CARGO_BIN_")
                || matches!(
                    k.as_ref(),
                    "CARGO_CRATE_NAME"
                        | "CARGO_PRIMARY_PACKAGE"
                        | "CARGO_TARGET_TMPDIR"
                        | "CARGO_RUSTC_CURRENT_DIR"
                )
            {
                cmd.env_remove(&key);
            }
        }
        // The target directory the test was built into.
        if let Some(target) = dir.parent() {
            cmd.env("CARGO_TARGET_DIR", target);
        }
        let status = cmd.status().expect("running cargo build");
        assert!(status.success(), "cargo build of the stack binaries failed");
        for b in STACK_BINARIES {
            assert!(dir.join(b).is_file(), "{} missing", dir.join(b).display());
        }
        dir
    })
    .clone()
}
