//! `cleave verify`: slice a result's pieces (and plates) into G-code and measure, with
//! the slicer, the support material the cut saves against the uncut model.

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;
use cleave::names::result_name_of;
use cleave::pipeline::{self, PipelineError, Request, SliceOutcome, SliceWith, Source};
use cleave::printability::{OverhangOptions, PoseOptions};
use cleave::report::{Record, Slicing, duration_text, record_slicing};
use cleave::settings::{Config, SlicerSettings};
use cleave::slicer::{Original, Sliced, slice_result};
use glam::DVec3;
use serde_json::{Value, json};

use super::connector_args::ConnectorArgs;
use super::decompose::{SAMPLE_NAME, load};
use super::progress::{Reporter, Ticker};
use super::{load_solid, print_json};

/// Arguments of `cleave verify`.
#[derive(Args)]
pub(crate) struct VerifyArgs {
    /// A result folder written by `cleave decompose`, or an STL file to decompose first
    /// (into `--out`, with the settings of `--config`'s [search]).
    #[arg(value_name = "MODEL_OR_OUTPUT_DIR")]
    path: PathBuf,
    /// A daemon configuration file: its [slicer] section says how to slice, and for an
    /// STL its [search] section how to cut.
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// The slicer program (instead of the configuration's, or `prusa-slicer`).
    #[arg(long, value_name = "PROGRAM")]
    slicer: Option<PathBuf>,
    /// A PrusaSlicer profile (.ini) to slice with.
    #[arg(long, value_name = "INI")]
    profile: Option<PathBuf>,
    /// The uncut model, when the result's record no longer finds it where it was.
    #[arg(long, value_name = "STL")]
    original: Option<PathBuf>,
    /// Folder the result of an STL goes into (`DIR/<model>/`).
    #[arg(long, value_name = "DIR", default_value = "out")]
    out: PathBuf,
    /// Replace an existing result folder (for an STL).
    #[arg(long)]
    force: bool,
    /// Do not arrange the pieces into plates.
    #[arg(long)]
    no_plates: bool,
    /// Print the report as JSON.
    #[arg(long)]
    json: bool,
    /// For an STL: the connectors (instead of the configuration's `[connectors]`).
    #[command(flatten)]
    connectors: ConnectorArgs,
}

/// A result folder and what verifying it needs.
struct Target {
    dir: PathBuf,
    model: String,
    pieces: Vec<String>,
    pins: Vec<(String, usize)>,
    original: cleave::mesh::Mesh,
    pose: PoseOptions,
    build_volume_mm: [f64; 3],
}

pub(crate) fn run(args: VerifyArgs) -> anyhow::Result<()> {
    let mut config = match &args.config {
        Some(path) => Config::load(path)?,
        None => Config::default(),
    };
    config.connectors = args.connectors.apply(config.connectors);
    let mut settings = config.slicer.clone().unwrap_or_default();
    if let Some(program) = &args.slicer {
        settings.executable = program.clone();
    }
    if let Some(profile) = &args.profile {
        anyhow::ensure!(
            profile.is_file(),
            "the profile {} does not exist",
            profile.display()
        );
        settings.profile = Some(profile.clone());
    }
    settings.plates &= !args.no_plates;
    settings.verify = true;
    cleave::slicer::check_arguments(&settings.arguments, settings.profile.is_some())
        .context("the slicer's arguments")?;
    let report = if args.path.is_dir() {
        slice_existing(&args, &config, &settings)?
    } else {
        slice_new(&args, &config, &settings)?
    };
    if args.json {
        print_json(&report_json(&report))
    } else {
        print_summary(&report);
        Ok(())
    }
}

/// A sliced result, for the report.
struct Report {
    dir: PathBuf,
    model: String,
    sliced: Sliced,
}

/// Slices a result folder in place; its pieces stay as they are.
fn slice_existing(
    args: &VerifyArgs,
    config: &Config,
    settings: &SlicerSettings,
) -> anyhow::Result<Report> {
    let target = from_result(args, config)?;
    let slicer = settings.slicer(target.build_volume_mm);
    let ticker = Ticker::start(format!(
        "{}: slicing {} piece{} with {}",
        target.model,
        target.pieces.len(),
        if target.pieces.len() == 1 { "" } else { "s" },
        slicer.executable.display()
    ));
    let sliced = slice_result(
        &target.dir,
        &target.model,
        &target.pieces,
        &target.pins,
        Some(Original {
            mesh: &target.original,
            pose: &target.pose,
        }),
        &slicer,
        &settings.options(),
    );
    drop(ticker);
    // The result stays whole; its record says how slicing went, unless it failed
    // where G-code from an earlier slicing is still there, which stays with its record.
    let recorded = record_slicing(&target.dir, sliced.as_ref());
    let sliced = match (sliced, recorded?) {
        (Ok(s), _) => s,
        (Err(e), true) => anyhow::bail!("{}: {e}", target.dir.display()),
        (Err(e), false) => anyhow::bail!(
            "{}: {e} (the G-code sliced before is kept)",
            target.dir.display()
        ),
    };
    Ok(Report {
        dir: target.dir,
        model: target.model,
        sliced,
    })
}

/// Decomposes an STL as the daemon would with `config`, and slices the result before
/// it is published.
fn slice_new(
    args: &VerifyArgs,
    config: &Config,
    settings: &SlicerSettings,
) -> anyhow::Result<Report> {
    let name = result_name_of(&args.path);
    let slicer = settings.slicer(config.search.build_volume_mm);
    let options = settings.options();
    let mut reporter = Reporter::new(args.path.display().to_string(), args.json);
    let request = Request {
        source: Source::File(&args.path),
        out: &args.out,
        name: &name,
        configure: &|bytes| config.decompose_config(bytes),
        slicing: Some(SliceWith {
            slicer: &slicer,
            options: &options,
            required: true,
        }),
        replace: args.force,
        max_input_bytes: config.max_input_bytes(),
        repair: config.repair_mode(),
    };
    let published = pipeline::run(&request, &mut |e| reporter.event(e));
    reporter.clear();
    let published = match published {
        Ok(p) => p,
        Err(PipelineError::Slice {
            dir: Some(dir),
            source,
        }) => anyhow::bail!("{}: {source}", dir.display()),
        Err(e @ PipelineError::Exists(_)) => return Err(e.into()),
        Err(e) => return Err(anyhow::Error::new(e).context(args.path.display().to_string())),
    };
    let sliced = match published.slicing {
        SliceOutcome::Done(sliced) => *sliced,
        // Slicing was required, so the pipeline fails rather than publish these.
        SliceOutcome::Off | SliceOutcome::Failed(_) => {
            anyhow::bail!("{}: the result was not sliced", published.dir.display())
        }
    };
    Ok(Report {
        dir: published.dir,
        model: name,
        sliced,
    })
}

/// Reads a result folder's record: its pieces, its settings and where its model was.
fn from_result(args: &VerifyArgs, config: &Config) -> anyhow::Result<Target> {
    let dir = args.path.clone();
    let record = Record::read(&dir)
        .with_context(|| format!("{} is not a cleave result folder", dir.display()))?;
    let pieces: Vec<String> = record
        .piece_files()
        .into_iter()
        .map(str::to_owned)
        .collect();
    anyhow::ensure!(
        !pieces.is_empty(),
        "{}: assembly.json lists no pieces",
        dir.display()
    );
    let source = &record.source;
    let recorded = source.path.as_ref().map(PathBuf::from);
    // A daemon's result sits in ROOT/outbox/<name>, its original in ROOT/done/.
    let in_done = dir
        .parent()
        .and_then(Path::parent)
        .map(|root| root.join("done").join(&source.file));
    let bundled = recorded.is_none() && source.file == SAMPLE_NAME;
    let original = match (&args.original, &recorded, &in_done) {
        (Some(path), _, _) => load_solid(path)?.mesh,
        (None, Some(path), _) if path.is_file() => load_solid(path)?.mesh,
        (None, _, Some(path)) if path.is_file() => load_solid(path)?.mesh,
        // `cleave decompose` without a model cut the bundled sample.
        (None, _, _) if bundled => load(None)?.0,
        (None, _, _) => anyhow::bail!(
            "cannot find the original model{}; pass it with --original FILE",
            recorded
                .map(|p| format!(" at {}", p.display()))
                .unwrap_or_default()
        ),
    };
    let settings = &record.settings;
    let overhang = OverhangOptions::default()
        .with_critical_angle_deg(settings.critical_angle_deg)
        .with_bed_tolerance_mm(settings.bed_tolerance_mm);
    // The pieces were cut for the recorded printer (none recorded: no limit).
    let build_volume = settings.build_volume_mm;
    let build_volume_mm = build_volume.unwrap_or(config.search.build_volume_mm);
    let model = if source.file.is_empty() {
        result_name_of(&dir)
    } else {
        result_name_of(Path::new(&source.file))
    };
    Ok(Target {
        original,
        pose: PoseOptions::default()
            .with_overhang(overhang)
            .with_build_volume(build_volume.map(DVec3::from)),
        dir,
        model,
        pieces,
        pins: record.pin_files(),
        build_volume_mm,
    })
}

/// The report `--json` prints: the saving's figures at the top level (`null` when
/// not measured), then the record's `slicing` section as written.
fn report_json(report: &Report) -> Value {
    let mut out = json!({
        "result": report.dir.display().to_string(),
        "model": report.model,
    });
    let slicing = serde_json::to_value(Slicing::from(&report.sliced)).unwrap_or_default();
    if let (Some(o), Some(support)) = (out.as_object_mut(), slicing["support"].as_object()) {
        o.extend(support.clone());
    }
    out["slicing"] = slicing;
    out
}

fn print_summary(report: &Report) {
    let (sliced, n) = (&report.sliced, report.sliced.pieces.len());
    println!(
        "{}: {n} piece{} sliced by {} in {:.1} s → {}",
        report.model,
        if n == 1 { "" } else { "s" },
        sliced.slicer,
        sliced.wall_s,
        report.dir.join(cleave::slicer::GCODE_DIR).display()
    );
    if let Some(s) = sliced.saving() {
        if s.support_before_cm3 > 0.0 {
            println!(
                "  support   before {:>8.2} cm³   after {:>8.2} cm³   saved {:.1} %",
                s.support_before_cm3, s.support_after_cm3, s.saving_pct
            );
        } else {
            println!(
                "  support   none needed uncut in its best pose; pieces {:.2} cm³",
                s.support_after_cm3
            );
        }
        if let Some(given) = s.support_as_given_cm3 {
            println!("            (as given, +Z up: {given:.2} cm³)");
        }
        println!(
            "  filament  before {:>8.2} cm³   after {:>8.2} cm³",
            s.filament_before_cm3, s.filament_after_cm3
        );
        println!(
            "  time      before {:>12}   after {:>12}",
            duration_text(s.time_before_s),
            duration_text(s.time_after_s)
        );
    }
    for (k, p) in sliced.plates.iter().enumerate() {
        let on: Vec<String> = p.pieces.iter().map(|i| (i + 1).to_string()).collect();
        println!(
            "  plate {}: pieces {}, {:.1} cm³, {}  ({})",
            k + 1,
            on.join(", "),
            p.stats.filament_cm3(),
            duration_text(p.stats.time_s.unwrap_or(0.0)),
            p.file
        );
    }
}
