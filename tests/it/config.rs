use std::path::{Path, PathBuf};

use assert_cmd::Command;

fn cleave() -> Command {
    Command::cargo_bin("cleave").unwrap()
}

fn example() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("config/cleave.toml")
}

#[test]
fn check_config_accepts_the_example() {
    let out = cleave()
        .arg("check-config")
        .arg(example())
        .assert()
        .success();
    let text = String::from_utf8(out.get_output().stdout.clone()).unwrap();
    assert_eq!(text.lines().count(), 1, "{text:?}");
    assert!(text.contains("cleave.toml: OK"), "{text}");
    assert!(text.contains("root /var/lib/cleave"), "{text}");
    assert!(text.contains("1 worker,"), "{text}");
    assert!(text.contains("method moga"), "{text}");
}

/// Runs `cleave check-config` on a file with `text` and returns the error line.
fn check_fails(dir: &Path, name: &str, text: &str) -> String {
    let path = dir.join(name);
    std::fs::write(&path, text).unwrap();
    let out = cleave().arg("check-config").arg(&path).assert().code(1);
    assert!(out.get_output().stdout.is_empty());
    let err = String::from_utf8(out.get_output().stderr.clone()).unwrap();
    assert_eq!(err.lines().count(), 1, "not one line: {err:?}");
    assert!(err.starts_with("cleave: "), "{err}");
    assert!(!err.contains("panicked"), "{err}");
    err
}

#[test]
fn check_config_rejects_a_broken_file_in_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let at =
        |name: &str, line_col: &str| format!("{}:{line_col}: ", dir.path().join(name).display());

    // The example with one key misspelt.
    let typo = std::fs::read_to_string(example())
        .unwrap()
        .replace("population = 50", "populaton = 50");
    let line = typo
        .lines()
        .position(|l| l.starts_with("populaton"))
        .unwrap()
        + 1;
    let e = check_fails(dir.path(), "typo.toml", &typo);
    assert!(e.contains(&at("typo.toml", &format!("{line}:1"))), "{e}");
    assert!(e.contains("unknown key 'populaton' in [search]"), "{e}");

    let e = check_fails(dir.path(), "type.toml", "workers = \"two\"\n");
    assert!(e.contains(&at("type.toml", "1:11")), "{e}");
    assert!(
        e.contains("'workers'") && e.contains("expected an integer"),
        "{e}"
    );

    let e = check_fails(dir.path(), "range.toml", "[search]\nsimplify = 0\n");
    assert!(e.contains(&at("range.toml", "2:12")), "{e}");
    assert!(e.contains("'simplify' in [search]"), "{e}");

    let e = check_fails(dir.path(), "syntax.toml", "[search\n");
    assert!(e.contains(&at("syntax.toml", "1:8")), "{e}");

    // A missing file is an input error too, and names the file.
    let out = cleave()
        .arg("check-config")
        .arg(dir.path().join("nope.toml"))
        .assert()
        .code(1);
    let err = String::from_utf8_lossy(&out.get_output().stderr).into_owned();
    assert!(err.contains("nope.toml"), "{err}");
    assert_eq!(err.lines().count(), 1, "{err:?}");
}
