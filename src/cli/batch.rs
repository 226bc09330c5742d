//! `cleave decompose` on several models: finds the inputs, names their result folders,
//! runs them one after another (or a few at once) and reports each as it finishes.
//!
//! Knows nothing of the search: each model goes through the pipeline as a single model
//! does. One model failing never stops the others.

use std::collections::HashSet;
use std::io::Write;
use std::num::NonZeroUsize;
use std::panic::{AssertUnwindSafe, catch_unwind};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::mpsc;
use std::time::Instant;

use anyhow::Context;
use cleave::decompose::DecomposeConfig;
use cleave::names::result_name_of;
use cleave::pipeline::{self, Request, Source};
use serde_json::json;

use super::progress::Reporter;
use super::round;

/// One model of a batch and the name of its result folder (`out/<name>/`).
#[derive(Debug)]
pub(crate) struct Input {
    pub path: PathBuf,
    pub name: String,
    /// One model of a 3MF that places several, as a file of its own.
    pub split: Option<Split>,
}

/// A model taken out of a file that holds several.
#[derive(Debug)]
pub(crate) struct Split {
    /// The name it is recorded under (`<file>-<object>.3mf`).
    pub file_name: String,
    /// A 3MF file holding it alone.
    pub bytes: Vec<u8>,
}

impl Input {
    /// How report lines name it: the file, and the object for a split one.
    fn label(&self) -> String {
        match &self.split {
            None => self.path.display().to_string(),
            Some(split) => format!("{} ({})", self.path.display(), split.file_name),
        }
    }
}

/// Turns the command line's paths into the models to run, in order: a folder stands
/// for its model files (see [`is_model_name`]) sorted by name, anything else for itself
/// (a missing or unreadable file then fails as that model's result).
///
/// A folder without a model file is an error for the whole run: it is almost always a
/// wrong path, and nothing has been started yet.
pub(crate) fn collect_inputs(paths: &[PathBuf]) -> anyhow::Result<Vec<Input>> {
    let mut models = Vec::new();
    for path in paths {
        if path.is_dir() {
            let found = models_in(path)?;
            if found.is_empty() {
                anyhow::bail!(
                    "{}: no model files (*.stl, *.obj, *.3mf) in this folder",
                    path.display()
                );
            }
            models.extend(found);
        } else {
            models.push(path.clone());
        }
    }
    Ok(name_inputs(
        models.into_iter().flat_map(split_file).collect(),
    ))
}

/// A file as the models it holds: itself, or one entry per model of a 3MF whose build
/// places several apart. A file that cannot be read or split stays one entry, and
/// fails with its reason when it runs.
fn split_file(path: PathBuf) -> Vec<(PathBuf, String, Option<Split>)> {
    let stem = result_name_of(&path);
    let name = path
        .file_name()
        .unwrap_or_default()
        .to_string_lossy()
        .into_owned();
    let models = cleave::input::is_package(&path)
        .then(|| cleave::input::read_bytes(&path, cleave::input::DEFAULT_MAX_INPUT_BYTES).ok())
        .flatten()
        .and_then(|bytes| cleave::input::split_models(&bytes, &name).ok().flatten());
    match models {
        None => vec![(path, stem, None)],
        Some(models) => models
            .into_iter()
            .map(|m| {
                let stem = format!("{stem}-{}", m.name);
                let split = Split {
                    file_name: format!("{stem}.3mf"),
                    bytes: m.bytes,
                };
                (path.clone(), cleave::names::result_name(&stem), Some(split))
            })
            .collect(),
    }
}

/// Whether `path` is one file that holds several models (a batch of its own).
pub(crate) fn holds_several(path: &Path) -> bool {
    split_file(path.to_path_buf()).len() > 1
}

fn models_in(dir: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let cannot = || format!("cannot read the folder {}", dir.display());
    let mut found = Vec::new();
    for entry in std::fs::read_dir(dir).with_context(cannot)? {
        let entry = entry.with_context(cannot)?;
        let path = entry.path();
        if is_model_name(&entry.file_name().to_string_lossy()) && path.is_file() {
            found.push(path);
        }
    }
    found.sort_by(|a, b| a.file_name().cmp(&b.file_name()));
    Ok(found)
}

/// Whether a file found in a folder is a model: `*.stl`, `*.obj` or `*.3mf` in any
/// letter case, and neither
/// hidden (`.x.stl`) nor a temporary name a download or an editor leaves behind
/// (`~x.stl`, `*.part`, `*.tmp`, `*.crdownload`), which may still be growing.
fn is_model_name(name: &str) -> bool {
    let lower = name.to_lowercase();
    let temporary = name.starts_with('~')
        || [".part", ".tmp", ".crdownload"]
            .iter()
            .any(|s| lower.ends_with(s));
    !name.starts_with('.') && !temporary && cleave::input::has_model_extension(name)
}

/// Gives every model a result folder of its own: its file stem, or, for a stem an
/// earlier input already has, the stem with the first free suffix `-2`, `-3`, ….
///
/// Names are compared ignoring case, since the output may sit on a case-insensitive
/// file system, and a suffixed name never takes another input's own stem, so each
/// model's folder is the same on every run with the same inputs (and a rerun finds its
/// earlier results rather than writing `-3`).
fn name_inputs(files: Vec<(PathBuf, String, Option<Split>)>) -> Vec<Input> {
    let own: HashSet<String> = files.iter().map(|(_, s, _)| s.to_lowercase()).collect();
    let mut used = HashSet::new();
    files
        .into_iter()
        .map(|(path, stem, split)| {
            let mut name = stem.clone();
            let mut k = 2;
            while used.contains(&name.to_lowercase())
                || (name != stem && own.contains(&name.to_lowercase()))
            {
                name = format!("{stem}-{k}");
                k += 1;
            }
            used.insert(name.to_lowercase());
            Input { path, name, split }
        })
        .collect()
}

/// How a batch runs and reports.
pub(crate) struct BatchOptions {
    /// Results go to `out/<name>/`.
    pub out: PathBuf,
    /// Replace an existing result of the same name.
    pub force: bool,
    /// One JSON object a line instead of text lines.
    pub json: bool,
    /// Models run at once.
    pub jobs: NonZeroUsize,
    /// Whether a model that is not a closed solid is repaired.
    pub repair: cleave::input::Repair,
}

/// A model's finished result, as its report line tells it.
struct Done {
    dir: PathBuf,
    cuts: usize,
    pieces: usize,
    overhang_before_mm2: f64,
    overhang_after_mm2: f64,
    wall_s: f64,
}

/// What a worker tells the reporting thread.
enum Event {
    Progress(usize, pipeline::Event),
    Finished(usize, Result<Done, String>),
}

/// Runs every model and prints one line for each as it finishes, then a summary.
/// Fails (exit 1) when any model failed; every good result is written regardless.
///
/// `jobs` workers take the next model in turn. Each search spreads over the shared
/// rayon pool, so one job already uses every core; more help when the serial parts
/// (loading, cutting the full mesh, pictures) are a large share. Only this thread
/// prints, so lines never interleave.
pub(crate) fn run(inputs: &[Input], config: &DecomposeConfig, opts: &BatchOptions) -> ExitCode {
    let start = Instant::now();
    let next = AtomicUsize::new(0);
    let (tx, rx) = mpsc::channel();
    let mut failed = 0;
    std::thread::scope(|s| {
        for _ in 0..opts.jobs.get().min(inputs.len()) {
            let tx = tx.clone();
            let next = &next;
            s.spawn(move || {
                loop {
                    let i = next.fetch_add(1, Ordering::Relaxed);
                    let Some(input) = inputs.get(i) else { break };
                    let mut progress = |e| {
                        let _ = tx.send(Event::Progress(i, e));
                    };
                    // A bug met by one model must not take the others' results with it.
                    let outcome = catch_unwind(AssertUnwindSafe(|| {
                        run_one(input, config, opts, &mut progress)
                    }))
                    .unwrap_or_else(|panic| {
                        Err(format!("internal error: {}", panic_message(&*panic)))
                    });
                    let _ = tx.send(Event::Finished(i, outcome));
                }
            });
        }
        drop(tx);
        let mut reporters: Vec<Reporter> = inputs
            .iter()
            .map(|input| Reporter::new(input.label(), opts.json))
            .collect();
        for event in rx {
            match event {
                Event::Progress(i, e) => reporters[i].event(e),
                Event::Finished(i, outcome) => {
                    for r in &mut reporters {
                        r.clear();
                    }
                    failed += usize::from(outcome.is_err());
                    let line = if opts.json {
                        json_line(&inputs[i].label(), &outcome)
                    } else {
                        text_line(&inputs[i].label(), &outcome)
                    };
                    say(&line);
                }
            }
        }
    });
    let n = inputs.len();
    let wall_s = start.elapsed().as_secs_f64();
    say(&if opts.json {
        json!({"summary": {"models": n, "ok": n - failed, "failed": failed, "wall_s": round(wall_s, 2)}})
            .to_string()
    } else {
        format!(
            "{n} model{}: {} ok, {failed} failed, {wall_s:.1} s",
            plural(n),
            n - failed
        )
    });
    if failed == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    }
}

/// Prints a result line on stdout. A reader that went away (`| head`) must not stop the
/// batch: the results on disk are what it is for, so a failed write is ignored.
fn say(line: &str) {
    let _ = writeln!(std::io::stdout().lock(), "{line}");
}

/// Runs one model through the pipeline; the error is one line without the path (the
/// report line names the model).
fn run_one(
    input: &Input,
    config: &DecomposeConfig,
    opts: &BatchOptions,
    events: &mut dyn FnMut(pipeline::Event),
) -> Result<Done, String> {
    let start = Instant::now();
    let request = Request {
        source: match &input.split {
            None => Source::File(&input.path),
            Some(split) => Source::Bytes {
                name: &split.file_name,
                bytes: &split.bytes,
            },
        },
        out: &opts.out,
        name: &input.name,
        configure: &|_| *config,
        slicing: None,
        replace: opts.force,
        max_input_bytes: cleave::input::DEFAULT_MAX_INPUT_BYTES,
        repair: opts.repair,
    };
    let p = pipeline::run(&request, events).map_err(|e| e.to_string())?;
    let d = &p.decomposition;
    Ok(Done {
        dir: p.dir,
        cuts: d.cuts.len(),
        pieces: d.pieces.len(),
        overhang_before_mm2: d.source.overhang_best_pose_mm2,
        overhang_after_mm2: d.overhang_mm2,
        wall_s: start.elapsed().as_secs_f64(),
    })
}

fn text_line(label: &str, outcome: &Result<Done, String>) -> String {
    match outcome {
        Ok(d) => format!(
            "ok  {} → {}  ({} cut{}, {} piece{}, overhang {:.0} → {:.0} mm², {:.1} s)",
            label,
            d.dir.display(),
            d.cuts,
            plural(d.cuts),
            d.pieces,
            plural(d.pieces),
            d.overhang_before_mm2,
            d.overhang_after_mm2,
            d.wall_s
        ),
        Err(reason) => format!("FAIL {label}: {}", one_line(reason)),
    }
}

fn json_line(label: &str, outcome: &Result<Done, String>) -> String {
    let model = label.to_owned();
    match outcome {
        Ok(d) => json!({
            "model": model,
            "ok": true,
            "out": d.dir.display().to_string(),
            "cuts": d.cuts,
            "pieces": d.pieces,
            "overhang_before_mm2": round(d.overhang_before_mm2, 1),
            "overhang_after_mm2": round(d.overhang_after_mm2, 1),
            "feasible": true,
            "wall_s": round(d.wall_s, 2),
        }),
        Err(reason) => json!({"model": model, "ok": false, "error": one_line(reason)}),
    }
    .to_string()
}

fn plural(n: usize) -> &'static str {
    if n == 1 { "" } else { "s" }
}

fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

fn panic_message(panic: &(dyn std::any::Any + Send)) -> &str {
    panic
        .downcast_ref::<&str>()
        .copied()
        .or_else(|| panic.downcast_ref::<String>().map(String::as_str))
        .unwrap_or("a panic")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_visible_finished_model_files_are_models() {
        for name in [
            "a.stl", "B.STL", "c.Stl", "d e.stl", "a.obj", "A.OBJ", "b.3mf", "B.3MF",
        ] {
            assert!(is_model_name(name), "{name}");
        }
        for name in [
            ".a.stl",
            "~a.stl",
            "a.stl.part",
            "a.stl.tmp",
            "a.stl.crdownload",
            "a.STL.PART",
            "a.3mf.part",
            "a.objx",
            "stl",
            ".3mf",
            "a.stl.txt",
        ] {
            assert!(!is_model_name(name), "{name}");
        }
    }

    fn names(paths: &[&str]) -> Vec<String> {
        name_inputs(
            paths
                .iter()
                .map(|p| (PathBuf::from(p), result_name_of(Path::new(p)), None))
                .collect(),
        )
        .into_iter()
        .map(|i| i.name)
        .collect()
    }

    #[test]
    fn a_repeated_stem_gets_the_first_free_suffix() {
        assert_eq!(names(&["a/x.stl", "b/x.stl"]), ["x", "x-2"]);
        assert_eq!(
            names(&["a/x.stl", "b/x.stl", "c/X.STL"]),
            ["x", "x-2", "X-3"]
        );
        // Another input's own stem is never taken by a suffix.
        assert_eq!(
            names(&["a/x.stl", "b/x.stl", "x-2.stl"]),
            ["x", "x-3", "x-2"]
        );
        assert_eq!(names(&["x-2.stl", "x.stl", "b/x.stl"]), ["x-2", "x", "x-3"]);
        assert_eq!(names(&["a.stl", "b.stl"]), ["a", "b"]);
    }
}
