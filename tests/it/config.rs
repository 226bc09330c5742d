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
    assert!(text.contains("method hybrid"), "{text}");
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

#[test]
fn the_example_parses_to_the_defaults() {
    use cleave::settings::Config;
    let parsed = Config::load(&example()).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(parsed, Config::default());
}

#[test]
fn check_config_refuses_each_value_out_of_range_with_its_place_and_key() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        // Passed once, then panicked the daemon's rescan timer.
        (
            "rescan_seconds = 1e-10\n",
            "1:18: 'rescan_seconds' must be between 0.1 and 86400 seconds, found 0.0000000001",
        ),
        (
            "rescan_seconds = 1e-9\n",
            "1:18: 'rescan_seconds' must be between 0.1 and 86400 seconds, found 0.000000001",
        ),
        (
            "settle_seconds = -1\n",
            "1:18: 'settle_seconds' must be between 0 and 3600 seconds, found -1",
        ),
        (
            "workers = 65\n",
            "1:11: 'workers' must be between 1 and 64, found 65",
        ),
        (
            "[search]\nmax_cuts = 100\n",
            "2:12: 'max_cuts' in [search] must be between 0 and 32, found 100",
        ),
        (
            "[search]\npopulation = 1\n",
            "2:14: 'population' in [search] must be between 4 and 10000, found 1",
        ),
        (
            "[search]\nsimplify = 2\n",
            "2:12: 'simplify' in [search] must be in (0, 1], found 2",
        ),
        (
            "[search]\ncritical_angle_deg = 200\n",
            "2:22: 'critical_angle_deg' in [search] must be strictly between 0 and 90 degrees, \
             found 200",
        ),
        (
            "[printer]\nwindow = 0\n",
            "2:10: 'window' in [printer] must be between 1 and 64, found 0",
        ),
        (
            "[printer]\nok_timeout_seconds = 0\n",
            "2:22: 'ok_timeout_seconds' in [printer] must be between 0.1 and 3600 seconds, found 0",
        ),
        (
            "[slicer]\ntimeout_seconds = 0.001\n",
            "2:19: 'timeout_seconds' in [slicer] must be between 1 and 86400 seconds, found 0.001",
        ),
    ];
    for (i, (text, message)) in cases.iter().enumerate() {
        let name = format!("range{i}.toml");
        let e = check_fails(dir.path(), &name, text);
        let path = dir.path().join(&name);
        assert_eq!(
            e,
            format!("cleave: {}:{message}\n", path.display()),
            "{text}"
        );
    }
}

#[test]
fn the_daemon_refuses_the_file_check_config_refuses() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("fast.toml");
    let root = dir.path().join("root");
    std::fs::write(
        &path,
        format!(
            "root = {:?}\nrescan_seconds = 1e-10\n",
            root.display().to_string()
        ),
    )
    .unwrap();
    let out = cleave()
        .arg("watch")
        .arg("--config")
        .arg(&path)
        .timeout(std::time::Duration::from_secs(20))
        .assert()
        .code(1);
    let err = String::from_utf8_lossy(&out.get_output().stderr).into_owned();
    assert!(
        err.contains("2:18: 'rescan_seconds' must be between"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
    assert!(!root.exists(), "the daemon started on {}", root.display());
}

#[test]
fn check_config_takes_the_ends_of_the_new_ranges() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("edges.toml");
    std::fs::write(
        &path,
        "settle_seconds = 0\nrescan_seconds = 0.1\nworkers = 64\n[search]\nmax_cuts = 0\n",
    )
    .unwrap();
    cleave().arg("check-config").arg(&path).assert().success();
}
