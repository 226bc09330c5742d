use std::path::Path;

use assert_cmd::Command;
use serde_json::Value;

use crate::util::sample;

/// `cleave decompose` with a search small enough for a test.
fn decompose() -> Command {
    let mut c = Command::cargo_bin("cleave").unwrap();
    c.arg("decompose").args([
        "--method",
        "moga",
        "--generations",
        "3",
        "--population",
        "8",
    ]);
    c
}

fn stdout(out: &assert_cmd::assert::Assert) -> String {
    String::from_utf8(out.get_output().stdout.clone()).unwrap()
}

/// A folder with the sample under two names, two broken models, and files a folder
/// scan must skip. Returns the folder.
fn mixed_folder(root: &Path) -> std::path::PathBuf {
    let dir = root.join("models");
    std::fs::create_dir(&dir).unwrap();
    let good = std::fs::read(sample()).unwrap();
    std::fs::write(dir.join("bunny_a.stl"), &good).unwrap();
    std::fs::write(dir.join("Bunny_B.STL"), &good).unwrap();
    std::fs::write(dir.join("truncated.stl"), &good[..10_000]).unwrap();
    let notes = "Print farm notes\n\nQueue the bunny twice, then the vase. Check the \
                 bed level before the overnight run and keep the PLA dry.\n";
    assert_ne!((notes.len() - 84) % 50, 0, "sized like a binary STL");
    std::fs::write(dir.join("notes.stl"), notes).unwrap();
    // Skipped: hidden, temporary, not STL.
    for skipped in [
        ".hidden.stl",
        "~lock.stl",
        "c.stl.part",
        "d.stl.crdownload",
        "e.txt",
    ] {
        std::fs::write(dir.join(skipped), &good).unwrap();
    }
    dir
}

#[test]
fn a_folder_keeps_the_good_results_and_reports_each_bad_file() {
    let tmp = tempfile::tempdir().unwrap();
    let models = mixed_folder(tmp.path());
    let out_dir = tmp.path().join("out");
    let out = decompose()
        .arg(&models)
        .arg("--out")
        .arg(&out_dir)
        .assert()
        .code(1);
    let text = stdout(&out);
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 5, "{text}");
    // One at a time, in name order (byte order: capitals first).
    for (line, (status, file)) in lines.iter().zip([
        ("ok  ", "Bunny_B.STL"),
        ("ok  ", "bunny_a.stl"),
        ("FAIL ", "notes.stl"),
        ("FAIL ", "truncated.stl"),
    ]) {
        assert!(
            line.starts_with(&format!("{status}{}", models.join(file).display())),
            "{line}"
        );
    }
    assert!(lines[0].contains(&format!("→ {}", out_dir.join("Bunny_B").display())));
    assert!(
        lines[0].contains("overhang") && lines[0].contains(" s)"),
        "{}",
        lines[0]
    );
    assert!(lines[2].contains("not an STL file"), "{}", lines[2]);
    assert!(lines[3].contains("truncated"), "{}", lines[3]);
    assert!(
        lines[4].starts_with("4 models: 2 ok, 2 failed, "),
        "{}",
        lines[4]
    );
    for name in ["bunny_a", "Bunny_B"] {
        assert!(out_dir.join(name).join("assembly.json").is_file(), "{name}");
    }
    let written: Vec<_> = std::fs::read_dir(&out_dir).unwrap().collect();
    assert_eq!(written.len(), 2, "{written:?}");
    let err = String::from_utf8_lossy(&out.get_output().stderr).to_string();
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn json_lines_count_models_and_failures() {
    let tmp = tempfile::tempdir().unwrap();
    let models = mixed_folder(tmp.path());
    // An open mesh, given as a file next to the folder: one triangle.
    let open = tmp.path().join("open.stl");
    let mut bytes = vec![0u8; 80];
    bytes.extend(1u32.to_le_bytes());
    bytes.extend([0u8; 12]);
    for c in [0f32, 0., 0., 1., 0., 0., 0., 1., 0.] {
        bytes.extend(c.to_le_bytes());
    }
    bytes.extend([0u8; 2]);
    std::fs::write(&open, bytes).unwrap();
    let out_dir = tmp.path().join("out");
    let out = decompose()
        .arg(&models)
        .arg(&open)
        .args(["--json", "--jobs", "2", "--out"])
        .arg(&out_dir)
        .assert()
        .code(1);
    let text = stdout(&out);
    let lines: Vec<Value> = text
        .lines()
        .map(|l| serde_json::from_str(l).unwrap_or_else(|e| panic!("{e}: {l}")))
        .collect();
    assert_eq!(lines.len(), 6, "{text}");
    let (models_lines, summary) = lines.split_at(5);
    let ok: Vec<&Value> = models_lines.iter().filter(|v| v["ok"] == true).collect();
    let failed: Vec<&Value> = models_lines.iter().filter(|v| v["ok"] == false).collect();
    assert_eq!((ok.len(), failed.len()), (2, 3), "{text}");
    for v in ok {
        let dir = Path::new(v["out"].as_str().unwrap());
        assert!(dir.join("assembly.json").is_file(), "{v}");
        assert!(v["cuts"].as_u64().is_some() && v["pieces"].as_u64().unwrap() >= 1);
        assert!(v["overhang_before_mm2"].as_f64().unwrap() > 0.0);
        assert!(v["overhang_after_mm2"].as_f64().unwrap() >= 0.0);
        assert!(v["wall_s"].as_f64().unwrap() >= 0.0);
    }
    for v in failed {
        assert!(!v["error"].as_str().unwrap().is_empty(), "{v}");
    }
    let open_line = models_lines
        .iter()
        .find(|v| v["model"] == open.display().to_string())
        .unwrap();
    assert!(
        open_line["error"].as_str().unwrap().contains("watertight"),
        "{open_line}"
    );
    let s = &summary[0]["summary"];
    assert_eq!(
        (&s["models"], &s["ok"], &s["failed"]),
        (&5.into(), &2.into(), &3.into())
    );
    assert!(s["wall_s"].as_f64().unwrap() > 0.0);
}

#[test]
fn the_same_stem_in_two_folders_gives_two_results() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (
        tmp.path().join("a/bunny.stl"),
        tmp.path().join("b/bunny.stl"),
    );
    for p in [&a, &b] {
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::copy(sample(), p).unwrap();
    }
    let out_dir = tmp.path().join("out");
    let run = |force: bool| {
        let mut c = decompose();
        c.arg(&a).arg(&b).arg("--out").arg(&out_dir);
        if force {
            c.arg("--force");
        }
        c.assert()
    };
    let text = stdout(&run(false).success());
    assert!(
        text.contains(&format!("→ {}", out_dir.join("bunny").display())),
        "{text}"
    );
    assert!(
        text.contains(&format!("→ {}", out_dir.join("bunny-2").display())),
        "{text}"
    );
    assert!(
        text.lines()
            .last()
            .unwrap()
            .starts_with("2 models: 2 ok, 0 failed"),
        "{text}"
    );
    for name in ["bunny", "bunny-2"] {
        let record = out_dir.join(name).join("assembly.json");
        let v: Value = serde_json::from_str(&std::fs::read_to_string(record).unwrap()).unwrap();
        assert!(!v["pieces"].as_array().unwrap().is_empty());
    }

    // A rerun never overwrites; with --force it replaces the same two names.
    let text = stdout(&run(false).code(1));
    assert_eq!(text.matches("already exists").count(), 2, "{text}");
    run(true).success();
    let mut names: Vec<String> = std::fs::read_dir(&out_dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
        .collect();
    names.sort();
    assert_eq!(names, ["bunny", "bunny-2"]);
}

#[test]
fn a_folder_without_models_is_one_line_and_exit_1() {
    let tmp = tempfile::tempdir().unwrap();
    std::fs::write(tmp.path().join(".hidden.stl"), "x").unwrap();
    std::fs::write(tmp.path().join("readme.txt"), "x").unwrap();
    let out = decompose()
        .arg(tmp.path())
        .arg("--out")
        .arg(tmp.path().join("out"))
        .assert()
        .code(1);
    let err = String::from_utf8_lossy(&out.get_output().stderr).to_string();
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("no model files"), "{err}");
    assert!(out.get_output().stdout.is_empty());
    assert!(!tmp.path().join("out").exists());
    decompose().args(["--jobs", "0"]).assert().code(2);
}

#[test]
fn one_model_file_keeps_the_single_model_output() {
    let tmp = tempfile::tempdir().unwrap();
    let out = decompose()
        .arg(sample())
        .arg("--json")
        .arg("--out")
        .arg(tmp.path())
        .assert()
        .success();
    let v: Value = serde_json::from_slice(&out.get_output().stdout).unwrap();
    assert!(!v["pieces"].as_array().unwrap().is_empty(), "{v}");
    assert!(v.get("summary").is_none());
    let out = decompose()
        .arg(sample())
        .arg("--out")
        .arg(tmp.path().join("text"))
        .assert()
        .success();
    let text = stdout(&out);
    assert!(text.contains("wrote "), "{text}");
}
