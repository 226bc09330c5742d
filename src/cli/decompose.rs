//! `cleave decompose` and `cleave apply`: find cuts (or take given ones) and write
//! print-ready pieces.

use std::io::{IsTerminal, Write};
use std::num::NonZeroUsize;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use clap::Args;
use cleave::decompose::{DecomposeConfig, Decomposition, apply_genome, decompose};
use cleave::mesh::{Mesh, into_solid, parse_stl};
use cleave::report::{Record, write_result};
use cleave::search::{CutGenome, Method, Progress, genome_from_genes};
use glam::DVec3;
use serde_json::json;

use super::batch::{self, BatchOptions};
use super::{PrintArgs, load_solid, parse_vec3, print_json};

/// The bundled sample, so `cleave decompose` works from any folder.
const SAMPLE: &[u8] = include_bytes!("../../samples/bunny_10pct.stl");
pub(crate) const SAMPLE_NAME: &str = "bunny_10pct.stl";

/// Settings shared by `decompose` and `apply`.
#[derive(Args, Clone)]
pub(crate) struct JobArgs {
    /// Fraction of the vertices the search's mesh keeps (1 = search the input as given).
    #[arg(long, default_value_t = 0.1, value_name = "RATIO")]
    simplify: f64,
    /// The printer's build volume (mm); every piece must fit it.
    #[arg(long, default_value = "250,210,210", value_name = "X,Y,Z", value_parser = parse_vec3)]
    build_volume: [f64; 3],
    /// Smallest piece, as a fraction of the model's volume.
    #[arg(long, default_value_t = 0.02, value_name = "FRACTION")]
    min_piece: f64,
    /// Do not engrave piece numbers into the cut faces.
    #[arg(long)]
    no_labels: bool,
    /// Folder for the result (`DIR/<model>/`); `decompose` uses `out` when not given,
    /// `apply` then writes nothing and only reports the objective.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Replace an existing result folder.
    #[arg(long)]
    force: bool,
    /// Print assembly.json on stdout instead of a summary (`decompose` on several
    /// models: one JSON object a line for each, then a summary object).
    #[arg(long)]
    json: bool,
    #[command(flatten)]
    print: PrintArgs,
}

impl JobArgs {
    fn config(&self) -> anyhow::Result<DecomposeConfig> {
        if !(self.simplify > 0.0 && self.simplify <= 1.0) {
            anyhow::bail!("--simplify must be in (0, 1]");
        }
        if !(0.0..0.5).contains(&self.min_piece) {
            anyhow::bail!("--min-piece must be in [0, 0.5)");
        }
        if self.build_volume.iter().any(|&x| x <= 0.0) {
            anyhow::bail!("--build-volume must be positive");
        }
        let mut c = DecomposeConfig::default();
        c.objective.pose = self
            .print
            .pose_options()?
            .with_build_volume(Some(DVec3::from(self.build_volume)));
        c.objective.min_piece_fraction = self.min_piece;
        c.simplify = self.simplify;
        c.label_pieces = !self.no_labels;
        Ok(c)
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
    #[arg(long, value_enum, default_value = "moga")]
    method: MethodArg,
    /// Seed: the same seed gives the same result.
    #[arg(long, default_value_t = 1)]
    seed: u64,
    /// Most cuts a solution may have.
    #[arg(long, default_value_t = 6, value_name = "K")]
    max_cuts: usize,
    /// Generations (NSGA-II).
    #[arg(long, default_value_t = 50, value_name = "G")]
    generations: usize,
    /// Population (NSGA-II).
    #[arg(long, default_value_t = 50, value_name = "P")]
    population: usize,
    /// Take the fewest cuts whose overhang is within this fraction of the model's
    /// best-pose overhang of the best found.
    #[arg(long, default_value_t = 0.05, value_name = "FRACTION")]
    overhang_tolerance: f64,
    /// CMA-ES as in the paper: each cut count started once at random, stopping when k
    /// cuts are no better than k − 1 (the default seeds, restarts and tries every k).
    #[arg(long)]
    cmaes_paper: bool,
    /// Models to decompose at once when given several (each search already uses
    /// every core).
    #[arg(long, default_value_t = NonZeroUsize::MIN, value_name = "N")]
    jobs: NonZeroUsize,
    #[command(flatten)]
    job: JobArgs,
}

#[derive(Clone, Copy, clap::ValueEnum)]
enum MethodArg {
    Moga,
    Cmaes,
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
    #[command(flatten)]
    job: JobArgs,
}

/// Loads the model or the bundled sample; returns it with its file name.
pub(crate) fn load(model: Option<&Path>) -> anyhow::Result<(Mesh, PathBuf)> {
    match model {
        Some(path) => Ok((load_solid(path)?.mesh, path.to_path_buf())),
        None => {
            let file = parse_stl(SAMPLE).context("the bundled sample is damaged")?;
            Ok((into_solid(file.mesh)?, PathBuf::from(SAMPLE_NAME)))
        }
    }
}

/// The model's result folder name: its file stem.
pub(crate) fn model_name(path: &Path) -> String {
    path.file_stem()
        .map_or_else(|| "model".into(), |s| s.to_string_lossy().into_owned())
}

/// Runs `cleave decompose`: one model (or the sample) as before, or a batch when given
/// several models or a folder.
pub(crate) fn run_decompose(args: DecomposeArgs) -> anyhow::Result<ExitCode> {
    let config = search_config(&args)?;
    match args.models.as_slice() {
        [] => run_single(&args, config, None).map(|()| ExitCode::SUCCESS),
        [one] if !one.is_dir() => run_single(&args, config, Some(one)).map(|()| ExitCode::SUCCESS),
        paths => {
            let inputs = batch::collect_inputs(paths)?;
            let opts = BatchOptions {
                out: args.job.out.clone().unwrap_or_else(|| PathBuf::from("out")),
                force: args.job.force,
                json: args.job.json,
                jobs: args.jobs,
            };
            Ok(batch::run(&inputs, &config, &opts))
        }
    }
}

fn search_config(args: &DecomposeArgs) -> anyhow::Result<DecomposeConfig> {
    let mut config = args.job.config()?;
    config.search.method = match args.method {
        MethodArg::Moga => Method::Moga,
        MethodArg::Cmaes => Method::Cmaes,
    };
    config.search.seed = args.seed;
    config.search.max_cuts = args.max_cuts.clamp(1, 32);
    config.search.generations = args.generations;
    config.search.population = args.population.max(4);
    config.overhang_tolerance = args.overhang_tolerance.max(0.0);
    config.search.cmaes_seeded = !args.cmaes_paper;
    Ok(config)
}

fn run_single(
    args: &DecomposeArgs,
    config: DecomposeConfig,
    model: Option<&Path>,
) -> anyhow::Result<()> {
    let (mesh, path) = load(model)?;
    let name = model_name(&path);
    let out = args.job.out.clone().unwrap_or_else(|| PathBuf::from("out"));
    refuse_existing(&out, args.job.force, &name)?;
    let show = std::io::stderr().is_terminal() && !args.job.json;
    let mut progress = |p: Progress| {
        if show {
            let best = p
                .best_overhang_mm2
                .map_or("-".into(), |b| format!("{b:.1} mm²"));
            eprint!(
                "\r\x1b[Ksearching: generation {}/{}  evaluations {}  best overhang {best}",
                p.generation, p.planned, p.evaluations
            );
            let _ = std::io::stderr().flush();
        }
    };
    let d = decompose(&mesh, &config, &mut progress).with_context(|| path.display().to_string())?;
    if show {
        eprintln!();
    }
    finish(&args.job, &out, &path, &name, &d, &config)
}

pub(crate) fn run_apply(args: ApplyArgs) -> anyhow::Result<()> {
    let config = args.job.config()?;
    let genome = match (&args.genome, &args.from) {
        (Some(g), _) => parse_genome(g)?,
        (None, Some(from)) => genome_from(from, args.solution.unwrap_or(0))?,
        (None, None) => anyhow::bail!("give --genome or --from with --solution"),
    };
    let (mesh, path) = load(Some(&args.model))?;
    let name = model_name(&path);
    if let Some(out) = &args.job.out {
        refuse_existing(out, args.job.force, &name)?;
    }
    let d = apply_genome(&mesh, &genome, &config).with_context(|| path.display().to_string())?;
    match &args.job.out {
        Some(out) => finish(&args.job, out, &path, &name, &d, &config),
        None if args.job.json => print_json(&objective_json(&d)),
        None => {
            println!(
                "{} cut{}, {} pieces, overhang {:.1} mm²{}",
                d.cuts.len(),
                if d.cuts.len() == 1 { "" } else { "s" },
                d.pieces.len(),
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
    job: &JobArgs,
    out: &Path,
    path: &Path,
    name: &str,
    d: &Decomposition,
    config: &DecomposeConfig,
) -> anyhow::Result<()> {
    let dir = write_result(out, name, path, d, config, job.force)?;
    if job.json {
        // What was written, read back through the same types.
        print!("{}", Record::read(&dir)?.to_json());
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
    if !d.feasible {
        println!(
            "  warning: no solution was found in which every piece is big enough and fits the \
             build volume; this is the closest (try more --max-cuts or --generations)"
        );
    }
    println!("  {} evaluations in {:.1} s", d.evaluations, d.wall_s);
    for s in &d.front {
        println!(
            "  front: {} cuts, {:.1} mm² (search mesh)",
            s.fitness.cuts, s.fitness.overhang_mm2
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
