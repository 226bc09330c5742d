//! The settings' unit tests: defaults, the example file, every refusal and its place.

use std::path::Path;
use std::time::Duration;

use glam::DVec3;

use super::limits;
use super::schema::fnv1a64;
use super::toml_errors::line_col;
use super::*;
use crate::decompose::DecomposeConfig;
use crate::printability::{OverhangOptions, PoseOptions};
use crate::search::{Method, ObjectiveConfig, SearchConfig};

fn parse(text: &str) -> Result<Config, ConfigError> {
    Config::parse(text, Path::new("cfg/cleave.toml"))
}

/// The one-line message of a text that must fail.
fn error(text: &str) -> String {
    let e = parse(text).expect_err("the text should be rejected");
    let message = e.to_string();
    assert_eq!(message.lines().count(), 1, "not one line: {message:?}");
    message
}

#[test]
fn empty_file_is_all_defaults() {
    assert_eq!(parse("").unwrap(), Config::default());
    assert_eq!(
        parse("# nothing\n\n[search]\n[log]\n").unwrap(),
        Config::default()
    );
}

#[test]
fn defaults_are_the_code_defaults_and_valid() {
    let c = Config::default();
    c.validate().unwrap();
    assert_eq!(c.root, Path::new("/var/lib/cleave"));
    assert_eq!(c.workers, 1);
    assert_eq!(c.search.seed_policy, SeedPolicy::Fixed);
    assert!(!c.search.cmaes_paper);
    assert_eq!(c.search.build_volume_mm, [250.0, 210.0, 210.0]);
    assert_eq!(c.log.level, LogLevel::Info);
    assert_eq!(c.log.format, LogFormat::Auto);
    // The default config maps to the library's default job but for the build volume,
    // which the library leaves unlimited.
    let mut expected = DecomposeConfig::default();
    expected.objective.pose.build_volume = Some(DVec3::new(250.0, 210.0, 210.0));
    assert_eq!(c.decompose_config(b"any"), expected);
}

/// A commented-out `[name]` section of the example, uncommented (up to the next
/// blank line).
fn example_section(name: &str) -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/cleave.toml");
    let text = std::fs::read_to_string(path).unwrap();
    let header = format!("# [{name}]");
    let section: String = text
        .lines()
        .skip_while(|l| *l != header)
        .take_while(|l| !l.is_empty())
        .filter_map(|l| l.strip_prefix("# ").or_else(|| (l == "#").then_some("")))
        .filter(|l| !l.starts_with('#'))
        .map(|l| format!("{l}\n"))
        .collect();
    assert!(section.starts_with(&header[2..]), "{section}");
    section
}

#[test]
fn the_examples_printer_section_uncommented_is_the_default() {
    let section = example_section("printer");
    let c = parse(&section).unwrap_or_else(|e| panic!("{e}\n{section}"));
    assert_eq!(c.printer, Some(PrinterSettings::default()));
    assert!(parse("[printer]\nspeed = 3\n").is_err());
    let e = parse("[printer]\nauto_print = true\n")
        .unwrap_err()
        .to_string();
    assert!(e.contains("auto_print") && e.contains("[slicer]"), "{e}");
    let both = parse("[printer]\nauto_print = true\n[slicer]\n").unwrap();
    assert!(both.auto_print());
    assert!(both.printer.unwrap().auto_print);
}

#[test]
fn the_examples_web_section_uncommented_is_the_default() {
    let section = example_section("web");
    let c = parse(&section).unwrap_or_else(|e| panic!("{e}\n{section}"));
    assert_eq!(c.web, Some(WebSettings::default()));
    for (text, needle) in [
        (
            "listen = \"localhost\"",
            "'listen' in [web] must be an address and port",
        ),
        (
            "listen = \"0.0.0.0:8765\"",
            "'token_file' in [web] must be a file",
        ),
        ("max_upload_mb = 0", "'max_upload_mb' in [web]"),
    ] {
        let e = error(&format!("[web]\n{text}\n"));
        assert!(e.contains(needle), "{text}: {e}");
    }
    let c = parse("[web]\nlisten = \"0.0.0.0:8765\"\ntoken_file = \"/etc/cleave/web.token\"\n")
        .unwrap();
    assert!(c.web.is_some());
    assert!(parse("[web]\nlisten = \"[::1]:8765\"\n").is_ok());
}

#[test]
fn a_farm_is_printer_tables_each_checked_for_its_kind() {
    let c = parse(
        "[search]\nbuild_volume_mm = [200.0, 200.0, 200.0]\n\
         [[printers]]\nname = \"mk3-a\"\nport = \"/dev/ttyACM0\"\n\
         [[printers]]\nname = \"ender\"\nkind = \"octoprint\"\nurl = \"http://octopi.local\"\n\
         api_key_file = \"/etc/cleave/ender.key\"\nbuild_volume_mm = [220.0, 220.0, 250.0]\n\
         [[printers]]\nname = \"voron\"\nkind = \"moonraker\"\nurl = \"http://voron.local:7125\"\n",
    )
    .unwrap_or_else(|e| panic!("{e}"));
    let farm = c.farm();
    let names: Vec<&str> = farm.iter().map(|p| p.name.as_str()).collect();
    assert_eq!(names, ["mk3-a", "ender", "voron"]);
    assert_eq!(
        farm[0].build_volume_mm,
        Some([200.0; 3]),
        "the search's volume"
    );
    assert_eq!(farm[1].build_volume_mm, Some([220.0, 220.0, 250.0]));
    assert_eq!(farm[2].kind, PrinterKind::Moonraker);
    assert!(!c.auto_print());
    // A farm of one is either section.
    assert_eq!(parse("[printer]\n").unwrap().farm().len(), 1);
    assert!(parse("").unwrap().farm().is_empty());
    for (text, needle) in [
        (
            "[printer]\n[[printers]]\nname = \"b\"\n",
            "'printer' must be absent when [[printers]]",
        ),
        (
            "[[printers]]\nname = \"a\"\n[[printers]]\nname = \"a\"\n",
            "'name' in [printers[1]] must be unique",
        ),
        (
            "[[printers]]\nname = \"../a\"\n",
            "'name' in [printers[0]] must be a name",
        ),
        (
            "[[printers]]\nname = \"a\"\nkind = \"octoprint\"\napi_key_file = \"k\"\n",
            "'url' in [printers[0]] must be the host's address",
        ),
        (
            "[[printers]]\nname = \"a\"\nkind = \"octoprint\"\nurl = \"http://h\"\n",
            "'api_key_file' in [printers[0]] must be a file",
        ),
        (
            "[[printers]]\nname = \"a\"\nurl = \"http://h\"\n",
            "'url' in [printers[0]] must be absent for a serial printer",
        ),
        (
            "[[printers]]\nname = \"a\"\nbuild_volume_mm = [0.0, 1.0, 1.0]\n",
            "'build_volume_mm' in [printers[0]]",
        ),
        (
            "[[printers]]\nname = \"a\"\nauto_print = true\n",
            "'auto_print' in [printers[0]]",
        ),
        ("[[printers]]\nname = \"a\"\nkind = \"klipper\"\n", "kind"),
    ] {
        let e = error(text);
        assert!(e.contains(needle), "{text}: {e}");
    }
    // Errors in an entry of the array point at the entry's line.
    let e = error("[[printers]]\nname = \"a\"\n[[printers]]\nname = \"b\"\nbaud = 1\n");
    assert!(e.starts_with("cfg/cleave.toml:5:"), "{e}");
}

#[test]
fn the_examples_slicer_section_uncommented_is_the_default() {
    let section = example_section("slicer");
    let c = parse(&section).unwrap_or_else(|e| panic!("{e}\n{section}"));
    assert_eq!(c.slicer, Some(SlicerSettings::default()));
    for (text, needle) in [
        ("arguments = [\"-o\", \"{output}\"]", "lack {input}"),
        (
            "arguments = [\"{input}\", \"-o\", \"{output}\"]\nprofile = \"Cargo.toml\"",
            "lack {config}",
        ),
        (
            "arguments = [\"{input}\", \"--output={output}\", \"{support}\"]",
            "whole argument",
        ),
        (
            "arguments = [\"{inptu}\", \"{output}\", \"{support}\"]",
            "not a placeholder",
        ),
        ("timeout_seconds = 0", "timeout_seconds"),
        (
            "profile = \"/nonexistent/printer.ini\"",
            "existing PrusaSlicer .ini",
        ),
        ("executable = \"\"", "executable"),
    ] {
        let e = parse(&format!("[slicer]\n{text}\n"))
            .unwrap_err()
            .to_string();
        assert!(e.contains(needle) && e.contains(":2:"), "{text}: {e}");
    }
    assert!(parse("[slicer]\nshell = true\n").is_err());
}

#[test]
fn example_file_documents_the_defaults() {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/cleave.toml");
    let parsed = Config::load(&path).unwrap_or_else(|e| panic!("{e}"));
    assert!(parsed.root.is_absolute(), "{}", parsed.root.display());
    // `root` may show a deployment's path; every other key must be its default.
    let defaults = Config::default();
    assert_eq!(
        Config {
            root: defaults.root.clone(),
            ..parsed
        },
        defaults
    );
    // Every key is written out, none left to its default by omission.
    let text = std::fs::read_to_string(&path).unwrap();
    let doc: toml::Table = text.parse().unwrap();
    let full = toml::Table::try_from(Config::default()).unwrap();
    for (key, value) in &full {
        assert!(doc.contains_key(key), "the example lacks '{key}'");
        if let toml::Value::Table(table) = value {
            let section = doc[key].as_table().unwrap();
            for name in table.keys() {
                assert!(section.contains_key(name), "the example lacks {key}.{name}");
            }
        }
    }
}

#[test]
fn unknown_key_at_the_top_names_line_and_key() {
    let e = error("workers = 2\nwokers = 3\n");
    assert!(
        e.starts_with("cfg/cleave.toml:2:1: unknown key 'wokers'"),
        "{e}"
    );
    assert!(e.contains("'workers'") && e.contains("'search'"), "{e}");
}

#[test]
fn unknown_key_in_a_section_names_line_key_and_section() {
    let e = error("[search]\nseed = 3\n\n populaton = 40\n");
    assert!(
        e.starts_with("cfg/cleave.toml:4:2: unknown key 'populaton' in [search] (expected one of"),
        "{e}"
    );
    assert!(e.contains("'population'"), "{e}");
    let e = error("[log]\nlevel = \"info\"\ncolour = true\n");
    assert!(
        e.starts_with("cfg/cleave.toml:3:1: unknown key 'colour' in [log]"),
        "{e}"
    );
    // A misspelt section is an unknown key at the top.
    let e = error("[serach]\nseed = 3\n");
    assert!(
        e.starts_with("cfg/cleave.toml:1:2: unknown key 'serach' ("),
        "{e}"
    );
}

#[test]
fn wrong_type_names_key_line_and_both_types() {
    assert_eq!(
        error("root = \"/srv\"\nworkers = \"two\"\n"),
        "cfg/cleave.toml:2:11: invalid type for 'workers': expected an integer, found a string"
    );
    assert_eq!(
        error("[search]\nlabel_pieces = 1\n"),
        "cfg/cleave.toml:2:16: invalid type for 'label_pieces' in [search]: \
         expected a boolean, found an integer"
    );
    let e = error("[search]\nbuild_volume_mm = [250, \"x\", 210]\n");
    assert!(
        e.starts_with("cfg/cleave.toml:2:25: invalid type for 'build_volume_mm' in [search]"),
        "{e}"
    );
    assert!(e.ends_with("expected a number, found a string"), "{e}");
    assert_eq!(
        error("[search]\nseed = 1.5\n"),
        "cfg/cleave.toml:2:8: invalid type for 'seed' in [search]: \
         expected an integer, found a float"
    );
    // An array of tables where a table belongs is named as such.
    let e = error("[[search]]\nseed = 1\n");
    assert!(
        e.ends_with("invalid type for 'search': expected a table, found an array"),
        "{e}"
    );
    let e = error("search = 3\n");
    assert!(
        e.contains(":1:10: invalid type for 'search': expected a table"),
        "{e}"
    );
    // Integers are taken for floats.
    assert_eq!(parse("settle_seconds = 5\n").unwrap().settle_seconds, 5.0);
}

#[test]
fn wrong_value_names_key_and_line() {
    let e = error("[search]\nmethod = \"annealing\"\n");
    assert!(
        e.starts_with("cfg/cleave.toml:2:10: invalid value for 'method' in [search]"),
        "{e}"
    );
    assert!(e.contains("'moga'") && e.contains("'cmaes'"), "{e}");
    let e = error("[log]\nlevel = \"loud\"\n");
    assert!(
        e.starts_with("cfg/cleave.toml:2:9: invalid value for 'level' in [log]"),
        "{e}"
    );
    let e = error("workers = -1\n");
    assert!(
        e.starts_with("cfg/cleave.toml:1:11: invalid value for 'workers'"),
        "{e}"
    );
    assert_eq!(
        error("workers = 99999999999999999999\n"),
        "cfg/cleave.toml:1:11: invalid value for 'workers': \
         99999999999999999999 is out of range"
    );
    let e = error("[search]\nbuild_volume_mm = [250, 210]\n");
    assert!(
        e.contains(":2:19: invalid value for 'build_volume_mm' in [search]"),
        "{e}"
    );
}

#[test]
fn broken_toml_names_line_and_column() {
    let e = error("workers = 1\nseed = = 2\n");
    assert!(e.starts_with("cfg/cleave.toml:2:"), "{e}");
    assert_eq!(
        error("workers = 1\nworkers = 2\n"),
        "cfg/cleave.toml:2:1: duplicate key 'workers'"
    );
    assert_eq!(
        error("[search]\n[log]\n[search]\n"),
        "cfg/cleave.toml:3:2: duplicate key 'search'"
    );
}

/// A key with a range: its section ("" at the top), its name, the range in words,
/// values just outside it and its ends (which are allowed).
struct Ranged {
    section: &'static str,
    key: &'static str,
    range: String,
    refused: &'static [&'static str],
    allowed: &'static [&'static str],
}

fn ranged(
    section: &'static str,
    key: &'static str,
    range: impl std::fmt::Display,
    refused: &'static [&'static str],
    allowed: &'static [&'static str],
) -> Ranged {
    Ranged {
        section,
        key,
        range: range.to_string(),
        refused,
        allowed,
    }
}

/// Every key with a numeric range and the limit it is checked against.
fn every_ranged_key() -> Vec<Ranged> {
    use limits::*;
    let volume = format!("three lengths, each {BUILD_VOLUME_MM}");
    vec![
        ranged("", "workers", WORKERS, &["0", "65"], &["1", "64"]),
        ranged(
            "",
            "settle_seconds",
            SETTLE_SECONDS,
            &["-1.5", "3600.5", "nan", "inf"],
            &["0", "3600"],
        ),
        // 1e-10 passed once and panicked the daemon's timer; 1e-9 spun a core.
        ranged(
            "",
            "rescan_seconds",
            RESCAN_SECONDS,
            &["1e-10", "1e-9", "0.09", "0", "86401", "inf"],
            &["0.1", "86400"],
        ),
        ranged(
            "search",
            "population",
            POPULATION,
            &["3", "10001"],
            &["4", "10000"],
        ),
        ranged(
            "search",
            "generations",
            GENERATIONS,
            &["100001"],
            &["0", "100000"],
        ),
        ranged("search", "max_cuts", MAX_CUTS, &["33", "99"], &["0", "32"]),
        ranged(
            "search",
            "search_triangles",
            SEARCH_TRIANGLES,
            &["199", "10000001"],
            &["200", "10000000"],
        ),
        ranged(
            "search",
            "simplify",
            SIMPLIFY,
            &["0", "1.5", "-0.5", "nan"],
            &["1", "0.000001"],
        ),
        ranged(
            "search",
            "critical_angle_deg",
            CRITICAL_ANGLE_DEG,
            &["0", "90", "200"],
            &["0.1", "89.9"],
        ),
        ranged(
            "search",
            "bed_tolerance_mm",
            BED_TOLERANCE_MM,
            &["-0.1", "10.5"],
            &["0", "10"],
        ),
        ranged(
            "search",
            "min_piece_fraction",
            MIN_PIECE_FRACTION,
            &["-0.1", "0.5", "1.5"],
            &["0", "0.49"],
        ),
        ranged(
            "search",
            "build_volume_mm",
            volume,
            &["[250, 0, 210]", "[250, 210, 10001]", "[-1, 210, 210]"],
            &["[10000, 10000, 10000]", "[0.1, 0.1, 0.1]"],
        ),
        ranged(
            "search",
            "overhang_tolerance",
            OVERHANG_TOLERANCE,
            &["-1", "1.5"],
            &["0", "1"],
        ),
        ranged(
            "printer",
            "baud",
            BAUD,
            &["0", "299", "4000001"],
            &["300", "4000000"],
        ),
        ranged("printer", "window", WINDOW, &["0", "65"], &["1", "64"]),
        ranged(
            "printer",
            "rx_buffer",
            RX_BUFFER,
            &["15", "65537"],
            &["16", "65536"],
        ),
        ranged(
            "printer",
            "ok_timeout_seconds",
            OK_TIMEOUT_SECONDS,
            &["0", "0.05", "3601"],
            &["0.1", "3600"],
        ),
        ranged(
            "printer",
            "request_timeout_seconds",
            REQUEST_TIMEOUT_SECONDS,
            &["0", "0.4", "601", "nan"],
            &["0.5", "600"],
        ),
        ranged(
            "web",
            "max_upload_mb",
            MAX_UPLOAD_MB,
            &["0", "65537"],
            &["1", "65536"],
        ),
        ranged(
            "slicer",
            "timeout_seconds",
            SLICER_TIMEOUT_SECONDS,
            &["0", "0.5", "86401"],
            &["1", "86400"],
        ),
        ranged(
            "slicer",
            "plate_gap_mm",
            PLATE_GAP_MM,
            &["-1", "101"],
            &["0", "100"],
        ),
    ]
}

fn with_section(section: &str, line: &str) -> String {
    if section.is_empty() {
        format!("{line}\n")
    } else {
        format!("[{section}]\n{line}\n")
    }
}

#[test]
fn every_range_is_checked_and_located() {
    for r in every_ranged_key() {
        let (line, described) = if r.section.is_empty() {
            (1, format!("'{}'", r.key))
        } else {
            (2, format!("'{}' in [{}]", r.key, r.section))
        };
        let column = r.key.len() + 4;
        for value in r.refused {
            let text = with_section(r.section, &format!("{} = {value}", r.key));
            let e = error(&text);
            let expected = format!(
                "cfg/cleave.toml:{line}:{column}: {described} must be {}, found ",
                r.range
            );
            assert!(e.starts_with(&expected), "{text}: {e}\nexpected {expected}");
        }
        for value in r.allowed {
            let text = with_section(r.section, &format!("{} = {value}", r.key));
            parse(&text).unwrap_or_else(|e| panic!("{text}: {e}"));
        }
    }
    // The ranges in words, as the command line shows them too.
    assert_eq!(limits::MAX_CUTS.to_string(), "between 0 and 32");
    assert_eq!(limits::SIMPLIFY.to_string(), "in (0, 1]");
    assert_eq!(limits::MIN_PIECE_FRACTION.to_string(), "in [0, 0.5)");
    assert_eq!(
        limits::CRITICAL_ANGLE_DEG.to_string(),
        "strictly between 0 and 90 degrees"
    );
    assert_eq!(
        limits::RESCAN_SECONDS.to_string(),
        "between 0.1 and 86400 seconds"
    );
    assert_eq!(
        error("rescan_seconds = 1e-10\n"),
        "cfg/cleave.toml:1:18: 'rescan_seconds' must be between 0.1 and 86400 seconds, \
         found 0.0000000001"
    );
    assert_eq!(
        error("workers = 0\n"),
        "cfg/cleave.toml:1:11: 'workers' must be between 1 and 64, found 0"
    );
    // Conditions that are no numeric range, and other ways of writing a key.
    let cases: &[(&str, &str, &str)] = &[
        ("root = \"\"", "'root' must be a folder", "1:8"),
        (
            "[printer]\nport = \"\"",
            "'port' in [printer] must be a device path",
            "2:8",
        ),
        (
            "[slicer]\nexecutable = \"\"",
            "'executable' in [slicer] must be a program",
            "2:14",
        ),
        ("search.simplify = 2", "'simplify' in [search]", "1:19"),
        (
            "search = { max_cuts = 99 }",
            "'max_cuts' in [search]",
            "1:23",
        ),
    ];
    for (text, what, at) in cases {
        let e = error(text);
        assert!(
            e.starts_with(&format!("cfg/cleave.toml:{at}: {what}")),
            "{text}: {e}"
        );
    }
}

/// The example file, with its commented-out sections uncommented: (section, line)
/// pairs, comments kept as comments.
fn example_lines() -> Vec<(String, String)> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("config/cleave.toml");
    let text = std::fs::read_to_string(path).unwrap();
    let (mut section, mut commented) = (String::new(), false);
    let mut lines = Vec::new();
    for raw in text.lines() {
        if let Some(name) = raw
            .trim_start_matches("# ")
            .strip_prefix('[')
            .and_then(|l| l.strip_suffix(']'))
        {
            section = name.to_string();
            commented = raw.starts_with("# ");
        }
        let line = match commented {
            true => raw
                .strip_prefix("# ")
                .unwrap_or(raw.trim_start_matches('#')),
            false => raw,
        };
        lines.push((section.clone(), line.to_string()));
    }
    lines
}

#[test]
fn the_example_states_every_range() {
    let lines = example_lines();
    for r in every_ranged_key() {
        let at = lines
            .iter()
            .position(|(s, l)| {
                // An optional key is shown commented out, with its range all the same.
                let l = l.strip_prefix("# ").unwrap_or(l);
                s == r.section && l.starts_with(&format!("{} = ", r.key))
            })
            .unwrap_or_else(|| panic!("the example has no {}.{}", r.section, r.key));
        let comment: Vec<&str> = lines[..at]
            .iter()
            .rev()
            .map_while(|(_, l)| l.strip_prefix('#'))
            .map(str::trim)
            .collect();
        let comment: Vec<&str> = comment.into_iter().rev().collect();
        let comment = comment.join(" ");
        assert!(
            comment.contains(&r.range),
            "the comment on {}.{} does not say \"{}\": {comment}",
            r.section,
            r.key,
            r.range
        );
    }
}

#[test]
fn validate_without_a_file_has_no_location() {
    let mut c = Config::default();
    c.search.simplify = Some(0.0);
    let e = c.validate().unwrap_err();
    assert_eq!(
        e.to_string(),
        "'simplify' in [search] must be in (0, 1], found 0"
    );
}

#[test]
fn io_errors_name_the_file() {
    let e = Config::load(Path::new("/nonexistent/cleave.toml")).unwrap_err();
    assert!(matches!(e, ConfigError::Io { .. }));
    let message = e.to_string();
    assert!(
        message.starts_with("/nonexistent/cleave.toml: cannot read: "),
        "{message}"
    );
    assert_eq!(message.lines().count(), 1);
}

#[test]
fn fnv_is_the_published_fnv1a64() {
    // Test vectors of the FNV reference (draft-eastlake-fnv).
    assert_eq!(fnv1a64(&[]), 0xcbf2_9ce4_8422_2325);
    assert_eq!(fnv1a64(&[b"a"]), 0xaf63_dc4c_8601_ec8c);
    assert_eq!(fnv1a64(&[b"foo", b"bar"]), fnv1a64(&[b"foobar"]));
    assert_eq!(fnv1a64(&[b"foobar"]), 0x8594_4171_f739_67e8);
}

#[test]
fn content_seed_is_stable_and_differs_between_inputs() {
    let mut s = SearchSettings {
        seed_policy: SeedPolicy::Content,
        seed: 7,
        ..SearchSettings::default()
    };
    let a = s.seed_for(b"solid a\nendsolid a\n");
    assert_eq!(a, s.seed_for(b"solid a\nendsolid a\n"));
    // Pinned: a change here changes every content-seeded job's result.
    assert_eq!(a, 0x5fcc_674c_e001_25c7);
    assert_ne!(a, s.seed_for(b"solid b\nendsolid b\n"));
    assert_ne!(a, s.seed_for(b""));
    s.seed = 8;
    assert_ne!(
        a,
        s.seed_for(b"solid a\nendsolid a\n"),
        "the seed takes part"
    );
    s.seed_policy = SeedPolicy::Fixed;
    assert_eq!(s.seed_for(b"solid a\nendsolid a\n"), 8);
    let c = Config {
        search: SearchSettings {
            seed_policy: SeedPolicy::Content,
            seed: 7,
            ..SearchSettings::default()
        },
        ..Config::default()
    };
    assert_eq!(c.decompose_config(b"solid a\nendsolid a\n").search.seed, a);
}

#[test]
fn decompose_config_maps_every_key() {
    let text = "
        [search]
        method = \"cmaes\"
        seed = 99
        seed_policy = \"fixed\"
        population = 12
        generations = 7
        max_cuts = 3
        cmaes_paper = true
        search_triangles = 3000
        simplify = 0.5
        critical_angle_deg = 30
        bed_tolerance_mm = 0.3
        min_piece_fraction = 0.1
        build_volume_mm = [180, 180, 100]
        overhang_tolerance = 0.2
        label_pieces = false
        [connectors]
        kind = \"none\"
        diameter_mm = 6
        clearance_mm = 0.2
        depth_clearance_mm = 0.5
        min_wall_mm = 2
        max_per_joint = 3
    ";
    let c = parse(text).unwrap();
    let defaults = DecomposeConfig::default();
    let expected = DecomposeConfig {
        search: SearchConfig {
            method: Method::Cmaes,
            seed: 99,
            max_cuts: 3,
            population: 12,
            generations: 7,
            cmaes_seeded: false,
            settled_mm2: 0.0,
        },
        objective: ObjectiveConfig {
            pose: PoseOptions {
                overhang: OverhangOptions {
                    critical_angle_deg: 30.0,
                    bed_tolerance_mm: 0.3,
                },
                build_volume: Some(DVec3::new(180.0, 180.0, 100.0)),
                ..defaults.objective.pose
            },
            min_piece_fraction: 0.1,
            joint_radius_mm: None,
        },
        fidelity: crate::decompose::Fidelity::Ratio(0.5),
        overhang_tolerance: 0.2,
        label_pieces: false,
        label: defaults.label,
        connectors: crate::connectors::ConnectorOptions {
            kind: crate::connectors::ConnectorKind::None,
            diameter_mm: Some(6.0),
            clearance_mm: 0.2,
            depth_clearance_mm: 0.5,
            min_wall_mm: 2.0,
            max_per_joint: 3,
        },
    };
    assert_eq!(c.decompose_config(b"model"), expected);
    // Every key of [connectors] too.
    let all = toml::Table::try_from(crate::connectors::ConnectorOptions {
        diameter_mm: Some(1.0),
        ..Default::default()
    })
    .unwrap();
    for (key, default) in &all {
        let given = text.parse::<toml::Table>().unwrap()["connectors"]
            .get(key)
            .cloned();
        assert!(given.is_some(), "the test does not set connectors.{key}");
        assert_ne!(
            given.as_ref(),
            Some(default),
            "connectors.{key} is set to its default"
        );
    }
    // Every key of [search] was set away from its default above.
    let set: toml::Table = text.parse().unwrap();
    let all = toml::Table::try_from(SearchSettings::default()).unwrap();
    for (key, default) in &all {
        let given = set["search"].get(key);
        assert!(given.is_some(), "the test does not set '{key}'");
        if key != "seed_policy" {
            assert_ne!(given, Some(default), "'{key}' is set to its default");
        }
    }
}

#[test]
fn the_daemon_keys_parse() {
    let c = parse(
        "root = \"/srv/cleave\"\nworkers = 3\nsettle_seconds = 0.5\nrescan_seconds = 600\n\
         [log]\nlevel = \"debug\"\nformat = \"plain\"\n",
    )
    .unwrap();
    assert_eq!(c.root, Path::new("/srv/cleave"));
    assert_eq!(c.workers, 3);
    assert_eq!(c.settle(), Duration::from_millis(500));
    assert_eq!(c.rescan(), Duration::from_secs(600));
    assert_eq!(c.log.level, LogLevel::Debug);
    assert_eq!(tracing::Level::from(c.log.level), tracing::Level::DEBUG);
    assert_eq!(c.log.format, LogFormat::Plain);
}

#[test]
fn columns_count_characters() {
    assert_eq!(line_col("", 0), (1, 1));
    assert_eq!(line_col("ab\ncd", 3), (2, 1));
    assert_eq!(line_col("ab\ncd", 4), (2, 2));
    assert_eq!(line_col("# é\nx", 5), (2, 1));
    assert_eq!(line_col("é = 1", 2), (1, 2));
    assert_eq!(line_col("é = 1", 3), (1, 3));
    assert_eq!(line_col("ab", 99), (1, 3));
}

#[test]
fn the_queue_needs_one_way_to_its_database_and_an_outbox() {
    let section = example_section("queue");
    let base = format!("{section}outbox = \"/srv/out\"\n");
    let c = parse(&format!("{base}url = \"postgres://cleave@db/cleave\"\n")).unwrap();
    let q = c.queue.unwrap();
    assert_eq!((q.lease_seconds, q.max_attempts), (60.0, 3));
    assert_eq!(q.connection_url().unwrap(), "postgres://cleave@db/cleave");
    for (text, needle) in [
        (base.clone(), "either url"),
        (
            format!("{base}url = \"postgres://a@b/c\"\nurl_file = \"/x\"\n"),
            "not both",
        ),
        (
            format!("{base}url = \"mysql://a@b/c\"\n"),
            "a PostgreSQL URL",
        ),
        (
            format!("{section}url = \"postgres://a@b/c\"\n"),
            "'outbox' in [queue]",
        ),
        (
            "[queue]\nurl = \"postgres://a@b/c\"\noutbox = \"/o\"\nlease_seconds = 0.5\n".into(),
            "'lease_seconds' in [queue]",
        ),
        (
            "[queue]\nurl = \"postgres://a@b/c\"\noutbox = \"/o\"\nmax_attempts = 0\n".into(),
            "'max_attempts' in [queue]",
        ),
        (
            format!("{base}url = \"postgres://a@b/c\"\nworker = \"two\\nlines\"\n"),
            "'worker' in [queue]",
        ),
    ] {
        let e = error(&text);
        assert!(e.contains(needle), "{needle:?} not in {e:?}\n{text}");
    }
}
