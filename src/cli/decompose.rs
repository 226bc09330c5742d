//! `cleave decompose` and `cleave apply`: find cuts (or take given ones) and write
//! print-ready pieces.

use std::num::NonZeroUsize;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use clap::Args;
use clap::builder::TypedValueParser as _;
use cleave::decompose::{DecomposeConfig, Decomposition, apply_genome};
use cleave::input::parse_model;
use cleave::mesh::Mesh;
use cleave::names::result_name_of;
use cleave::pipeline::{self, PipelineError, Request, Source};
use cleave::report::{Record, write_result};
use cleave::search::{CutGenome, Method, genome_from_genes};
use cleave::settings::{SearchSettings, limits};
use serde_json::json;

use super::batch::{self, BatchOptions};
use super::connector_args::ConnectorArgs;
use super::flags::{self, Lengths};
use super::progress::Reporter;
use super::{PrintArgs, load_solid, print_json};

/// The bundled sample, so `cleave decompose` works from any folder.
const SAMPLE: &[u8] = include_bytes!("../../samples/bunny_10pct.stl");
pub(crate) const SAMPLE_NAME: &str = "bunny_10pct.stl";

/// Settings shared by `decompose` and `apply`.
#[derive(Args, Clone)]
pub(crate) struct JobArgs {
    /// Search a copy of a larger model simplified to about this many triangles (a
    /// smaller model is searched as given).
    #[arg(long, value_name = "N", allow_negative_numbers = true,
          default_value_t = SearchSettings::default().search_triangles,
          value_parser = flags::whole::<usize>(limits::SEARCH_TRIANGLES))]
    search_triangles: usize,
    /// Instead, search a copy keeping this fraction of the vertices, whatever the
    /// model's size (1 = search the input as given).
    #[arg(long, value_name = "RATIO", allow_negative_numbers = true,
          value_parser = flags::number(limits::SIMPLIFY))]
    simplify: Option<f64>,
    /// The printer's build volume (mm); every piece must fit it.
    #[arg(long, value_name = "X,Y,Z", allow_hyphen_values = true,
          default_value_t = Lengths(SearchSettings::default().build_volume_mm),
          value_parser = flags::build_volume())]
    build_volume: Lengths,
    /// Smallest piece, as a fraction of the model's volume.
    #[arg(long, value_name = "FRACTION", allow_negative_numbers = true,
          default_value_t = SearchSettings::default().min_piece_fraction,
          value_parser = flags::number(limits::MIN_PIECE_FRACTION))]
    min_piece: f64,
    /// Do not engrave piece numbers into the cut faces.
    #[arg(long)]
    no_labels: bool,
    /// Replace an existing result folder.
    #[arg(long)]
    force: bool,
    /// Refuse a model that is not a closed solid instead of repairing it.
    #[arg(long)]
    no_repair: bool,
    #[command(flatten)]
    print: PrintArgs,
    #[command(flatten)]
    connectors: ConnectorArgs,
}

impl JobArgs {
    /// Whether a model that is not a closed solid is repaired.
    fn repair(&self) -> cleave::input::Repair {
        if self.no_repair {
            cleave::input::Repair::Refused
        } else {
            cleave::input::Repair::Allowed
        }
    }

    /// The `[search]` settings these flags set; the search's own keep their defaults.
    fn settings(&self) -> SearchSettings {
        SearchSettings {
            search_triangles: self.search_triangles,
            simplify: self.simplify,
            build_volume_mm: self.build_volume.0,
            min_piece_fraction: self.min_piece,
            label_pieces: !self.no_labels,
            critical_angle_deg: self.print.critical_angle,
            bed_tolerance_mm: self.print.bed_tolerance,
            ..SearchSettings::default()
        }
    }

    fn config(&self) -> anyhow::Result<DecomposeConfig> {
        self.config_of(&self.settings())
    }

    /// The job `settings` describe, mapped as the daemon maps its `[search]`.
    fn config_of(&self, settings: &SearchSettings) -> anyhow::Result<DecomposeConfig> {
        // Each flag was checked as it was parsed; this is the daemon's check of the
        // whole, so a flag that escaped its limit cannot reach the search.
        settings.validate()?;
        // The seed policy is fixed: the model's bytes do not take part.
        let mut config = settings.decompose_config(&[]);
        config.objective.pose.mode = self.print.pose_mode();
        config.connectors = self.connectors.apply(config.connectors);
        cleave::settings::validate_connectors(&config.connectors)?;
        Ok(config)
    }
}

/// Arguments of `cleave decompose`.
#[derive(Args)]
pub(crate) struct DecomposeArgs {
    /// STL files, or folders standing for every `*.stl` directly inside; without any,
    /// the bundled sample (the Stanford Bunny at 10 %).
    #[arg(value_name = "MODEL")]
    models: Vec<PathBuf>,
    /// The optimiser.
    #[arg(long, value_enum, default_value_t = MethodArg::from(SearchSettings::default().method))]
    method: MethodArg,
    /// Seed: the same seed gives the same result.
    #[arg(long, allow_negative_numbers = true,
          default_value_t = SearchSettings::default().seed,
          value_parser = flags::whole::<u64>(limits::SEED))]
    seed: u64,
    /// Most cuts a solution may have (0 leaves the model uncut).
    #[arg(long, value_name = "K", allow_negative_numbers = true,
          default_value_t = SearchSettings::default().max_cuts,
          value_parser = flags::whole::<usize>(limits::MAX_CUTS))]
    max_cuts: usize,
    /// Generations (NSGA-II).
    #[arg(long, value_name = "G", allow_negative_numbers = true,
          default_value_t = SearchSettings::default().generations,
          value_parser = flags::whole::<usize>(limits::GENERATIONS))]
    generations: usize,
    /// Population (NSGA-II).
    #[arg(long, value_name = "P", allow_negative_numbers = true,
          default_value_t = SearchSettings::default().population,
          value_parser = flags::whole::<usize>(limits::POPULATION))]
    population: usize,
    /// Take the fewest cuts whose overhang is within this fraction of the model's
    /// best-pose overhang of the best found.
    #[arg(long, value_name = "FRACTION", allow_negative_numbers = true,
          default_value_t = SearchSettings::default().overhang_tolerance,
          value_parser = flags::number(limits::OVERHANG_TOLERANCE))]
    overhang_tolerance: f64,
    /// CMA-ES as in the paper: each cut count started once at random, stopping when k
    /// cuts are no better than k − 1 (the default seeds, restarts and tries every k).
    #[arg(long)]
    cmaes_paper: bool,
    /// Models to decompose at once when given several (each search already uses
    /// every core).
    #[arg(long, value_name = "N", allow_negative_numbers = true,
          default_value_t = NonZeroUsize::MIN,
          value_parser = flags::whole::<usize>(limits::JOBS).try_map(NonZeroUsize::try_from))]
    jobs: NonZeroUsize,
    /// Folder for the results (`DIR/<model>/`).
    #[arg(long, value_name = "DIR", default_value = "out")]
    out: PathBuf,
    /// Print assembly.json on stdout instead of a summary (on several models: one JSON
    /// object a line for each, then a summary object).
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    job: JobArgs,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum MethodArg {
    /// Scouts, then CMA-ES per number of cuts with a budget that follows progress (the
    /// best result for the time).
    Hybrid,
    /// NSGA-II, the paper's MOGA: the whole front in one run of fixed length.
    Moga,
    /// CMA-ES with fixed budgets per number of cuts (the paper's with --cmaes-paper).
    Cmaes,
}

impl From<Method> for MethodArg {
    fn from(method: Method) -> Self {
        match method {
            Method::Hybrid => MethodArg::Hybrid,
            Method::Moga => MethodArg::Moga,
            Method::Cmaes => MethodArg::Cmaes,
        }
    }
}

impl From<MethodArg> for Method {
    fn from(method: MethodArg) -> Self {
        match method {
            MethodArg::Hybrid => Method::Hybrid,
            MethodArg::Moga => Method::Moga,
            MethodArg::Cmaes => Method::Cmaes,
        }
    }
}

/// Arguments of `cleave apply`.
#[derive(Args)]
pub(crate) struct ApplyArgs {
    /// The STL file.
    model: PathBuf,
    /// The genome: 5 numbers in [0, 1] per cut, comma-separated.
    #[arg(
        long,
        value_name = "G1,G2,…",
        allow_hyphen_values = true,
        conflicts_with = "from"
    )]
    genome: Option<String>,
    /// Take a solution from a stored result's Pareto front.
    #[arg(long, value_name = "assembly.json", requires = "solution")]
    from: Option<PathBuf>,
    /// Which solution of `--from`'s front (0 = fewest cuts).
    #[arg(long, value_name = "K")]
    solution: Option<usize>,
    /// Write the pieces to `DIR/<model>/`; without it nothing is written and only the
    /// objective is reported.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Print assembly.json (with --out) or the objective on stdout as JSON.
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    job: JobArgs,
}

/// Loads the model or the bundled sample; returns it with its file name.
pub(crate) fn load(model: Option<&Path>) -> anyhow::Result<(Mesh, PathBuf)> {
    match model {
        Some(path) => Ok((load_solid(path)?.mesh, path.to_path_buf())),
        None => {
            let model =
                parse_model(SAMPLE, SAMPLE_NAME).context("the bundled sample is damaged")?;
            Ok((model.mesh, PathBuf::from(SAMPLE_NAME)))
        }
    }
}

/// Runs `cleave decompose`: one model (or the sample) as before, or a batch when given
/// several models or a folder.
pub(crate) fn run_decompose(args: DecomposeArgs) -> anyhow::Result<ExitCode> {
    super::trace_if_asked();
    let config = search_config(&args)?;
    match args.models.as_slice() {
        [] => run_single(&args, config, None).map(|()| ExitCode::SUCCESS),
        [one] if !one.is_dir() && !batch::holds_several(one) => {
            run_single(&args, config, Some(one)).map(|()| ExitCode::SUCCESS)
        }
        paths => {
            let inputs = batch::collect_inputs(paths)?;
            let opts = BatchOptions {
                out: args.out.clone(),
                force: args.job.force,
                json: args.json,
                jobs: args.jobs,
                repair: args.job.repair(),
            };
            Ok(batch::run(&inputs, &config, &opts))
        }
    }
}

fn search_config(args: &DecomposeArgs) -> anyhow::Result<DecomposeConfig> {
    let settings = SearchSettings {
        method: args.method.into(),
        seed: args.seed,
        max_cuts: args.max_cuts,
        generations: args.generations,
        population: args.population,
        overhang_tolerance: args.overhang_tolerance,
        cmaes_paper: args.cmaes_paper,
        ..args.job.settings()
    };
    args.job.config_of(&settings)
}

fn run_single(
    args: &DecomposeArgs,
    config: DecomposeConfig,
    model: Option<&Path>,
) -> anyhow::Result<()> {
    let (source, path) = match model {
        Some(path) => (Source::File(path), path.to_path_buf()),
        None => (
            Source::Bytes {
                name: SAMPLE_NAME,
                bytes: SAMPLE,
            },
            PathBuf::from(SAMPLE_NAME),
        ),
    };
    let name = result_name_of(&path);
    let out = args.out.clone();
    let mut reporter = Reporter::new(path.display().to_string(), args.json);
    let request = Request {
        source,
        out: &out,
        name: &name,
        configure: &|_| config,
        slicing: None,
        replace: args.job.force,
        max_input_bytes: cleave::input::DEFAULT_MAX_INPUT_BYTES,
        repair: args.job.repair(),
    };
    let published = pipeline::run(&request, &mut |e| reporter.event(e));
    reporter.clear();
    let published = match published {
        Ok(p) => p,
        Err(PipelineError::Exists(target)) => {
            anyhow::bail!(
                "{} already exists (pass --force to replace it)",
                target.display()
            )
        }
        Err(e) => return Err(anyhow::Error::new(e).context(path.display().to_string())),
    };
    finish(
        args.json,
        &path,
        &published.dir,
        &published.decomposition,
        &config,
    )
}

pub(crate) fn run_apply(args: ApplyArgs) -> anyhow::Result<()> {
    let config = args.job.config()?;
    let genome = match (&args.genome, &args.from) {
        (Some(g), _) => parse_genome(g)?,
        (None, Some(from)) => genome_from(from, args.solution.unwrap_or(0))?,
        (None, None) => anyhow::bail!("give --genome or --from with --solution"),
    };
    let (mesh, path) = load(Some(&args.model))?;
    let name = result_name_of(&path);
    if let Some(out) = &args.out {
        refuse_existing(out, args.job.force, &name)?;
    }
    let d = apply_genome(&mesh, &genome, &config).with_context(|| path.display().to_string())?;
    match &args.out {
        Some(out) => {
            let dir = write_result(out, &name, &path, &d, &config, args.job.force)?;
            finish(args.json, &path, &dir, &d, &config)
        }
        None if args.json => print_json(&objective_json(&d)),
        None => {
            println!(
                "{} cut{}, {} piece{}, overhang {:.1} mm²{}",
                d.cuts.len(),
                if d.cuts.len() == 1 { "" } else { "s" },
                d.pieces.len(),
                if d.pieces.len() == 1 { "" } else { "s" },
                d.overhang_mm2,
                if d.feasible { "" } else { " (infeasible)" }
            );
            Ok(())
        }
    }
}

fn refuse_existing(out: &Path, force: bool, name: &str) -> anyhow::Result<()> {
    let target = out.join(name);
    if target.exists() && !force {
        anyhow::bail!(
            "{} already exists (pass --force to replace it)",
            target.display()
        );
    }
    Ok(())
}

fn finish(
    json: bool,
    path: &Path,
    dir: &Path,
    d: &Decomposition,
    config: &DecomposeConfig,
) -> anyhow::Result<()> {
    if json {
        // What was written, read back through the same types.
        print!("{}", Record::read(dir)?.to_json());
        return Ok(());
    }
    let best = d.source.overhang_best_pose_mm2;
    println!(
        "{}: {} cut{}, {} piece{}; overhang {:.1} → {:.1} mm² ({:.1} % less than its best pose uncut)",
        path.display(),
        d.cuts.len(),
        if d.cuts.len() == 1 { "" } else { "s" },
        d.pieces.len(),
        if d.pieces.len() == 1 { "" } else { "s" },
        best,
        d.overhang_mm2,
        if best > 0.0 {
            100.0 * (1.0 - d.overhang_mm2 / best)
        } else {
            0.0
        },
    );
    if let Some(why) = d.infeasible(config) {
        println!("  warning: {why}");
    }
    println!("  {} evaluations in {:.1} s", d.evaluations, d.wall_s);
    for s in &d.front {
        println!(
            "  front: {} cut{}, {:.1} mm² ({:.1} on the search mesh)",
            s.fitness.cuts,
            if s.fitness.cuts == 1 { "" } else { "s" },
            s.fitness.overhang_mm2,
            s.search_fitness.overhang_mm2
        );
    }
    println!("wrote {}", dir.display());
    Ok(())
}

fn parse_genome(s: &str) -> anyhow::Result<CutGenome> {
    let genes: Vec<f64> = s
        .split(',')
        .map(|t| {
            t.trim()
                .parse::<f64>()
                .with_context(|| format!("--genome: {t:?} is not a number"))
        })
        .collect::<anyhow::Result<_>>()?;
    if genes.is_empty() || !genes.len().is_multiple_of(5) {
        anyhow::bail!("--genome needs 5 numbers per cut, got {}", genes.len());
    }
    if genes.iter().any(|g| !(0.0..=1.0).contains(g)) {
        anyhow::bail!("--genome values must be in [0, 1]");
    }
    Ok(genome_from_genes(&genes))
}

fn genome_from(path: &Path, k: usize) -> anyhow::Result<CutGenome> {
    let record = Record::read_file(path)?;
    let s = record.pareto.get(k).with_context(|| {
        format!(
            "{} has {} solutions; --solution {k} is not one",
            path.display(),
            record.pareto.len()
        )
    })?;
    if s.genome.is_empty() {
        return Ok(Vec::new());
    }
    let genes: Vec<String> = s.genome.iter().map(ToString::to_string).collect();
    parse_genome(&genes.join(","))
}

/// What `cleave apply --json` prints when nothing is written: the objective.
fn objective_json(d: &Decomposition) -> serde_json::Value {
    json!({
        "overhang_mm2": d.overhang_mm2,
        "cuts": d.cuts.len(),
        "feasible": d.feasible,
        "pieces": d.pieces.iter().map(|p| p.overhang_mm2).collect::<Vec<_>>(),
    })
}
