//! The systemd unit shipped in `systemd/`: the hardening it promises, and
//! `systemd-analyze verify` finding nothing to say about it.
//!
//! Without `systemd-analyze` the check is skipped with a note, unless
//! `CLEAVE_REQUIRE_SYSTEMD` is set (as CI does): then it fails.

use std::path::{Path, PathBuf};
use std::process::Command;

/// `systemd-analyze` on the PATH, or None when it may be skipped.
fn systemd_analyze() -> Option<PathBuf> {
    let found = std::env::var_os("PATH").and_then(|p| {
        std::env::split_paths(&p)
            .map(|d| d.join("systemd-analyze"))
            .find(|c| c.is_file())
    });
    if found.is_none() {
        assert!(
            std::env::var_os("CLEAVE_REQUIRE_SYSTEMD").is_none(),
            "CLEAVE_REQUIRE_SYSTEMD is set but systemd-analyze is not installed \
             (Debian: apt-get install systemd)"
        );
        eprintln!("SKIPPED: systemd-analyze is not installed");
    }
    found
}

#[test]
fn the_systemd_unit_verifies() {
    let Some(analyze) = systemd_analyze() else {
        return;
    };
    let unit = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("systemd/cleave.service"),
    )
    .unwrap();
    for key in [
        "Type=notify",
        "User=cleave",
        "Restart=on-failure",
        "ProtectSystem=strict",
        "ReadWritePaths=",
        "NoNewPrivileges=yes",
        "PrivateTmp=yes",
        "ProtectHome=yes",
    ] {
        assert!(unit.contains(key), "the unit lacks {key}");
    }
    let dir = tempfile::tempdir().unwrap();
    let local = dir.path().join("cleave.service");
    std::fs::write(
        &local,
        unit.replace("/usr/local/bin/cleave", env!("CARGO_BIN_EXE_cleave")),
    )
    .unwrap();
    let out = Command::new(analyze)
        .arg("verify")
        .arg(&local)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        out.stderr.is_empty(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
