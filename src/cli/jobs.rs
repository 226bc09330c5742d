//! `cleave submit` and `cleave jobs`: the shared queue (`[queue]`) from any machine.

use std::path::PathBuf;

use anyhow::Context;
use clap::Args;
use cleave::queue::Queue;
use cleave::settings::{Config, QueueSettings};
use serde_json::json;

use super::print_json;

/// Arguments of `cleave submit`.
#[derive(Args)]
pub(crate) struct SubmitArgs {
    /// The model files (STL, OBJ, 3MF).
    #[arg(required = true)]
    models: Vec<PathBuf>,
    /// The daemon configuration whose `[queue]` to submit to.
    #[arg(long, value_name = "FILE")]
    config: PathBuf,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

/// Arguments of `cleave jobs`.
#[derive(Args)]
pub(crate) struct JobsArgs {
    /// The daemon configuration whose `[queue]` to list.
    #[arg(long, value_name = "FILE")]
    config: PathBuf,
    /// Only jobs in this state.
    #[arg(long, value_parser = ["queued", "running", "done", "failed"])]
    state: Option<String>,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
}

/// The configuration at `path` and its `[queue]`.
fn with_queue(path: &std::path::Path) -> anyhow::Result<(Config, QueueSettings)> {
    let config = Config::load(path)?;
    let queue = config.queue.clone().with_context(|| {
        format!(
            "{} has no [queue]: there is no shared queue to use",
            path.display()
        )
    })?;
    Ok((config, queue))
}

fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    Ok(tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()?)
}

async fn connect(settings: &QueueSettings) -> anyhow::Result<Queue> {
    let url = settings
        .connection_url()
        .context("cannot read queue.url_file")?;
    // A server that is starting (or restarting) asks to be asked again in a moment;
    // a farm's scripts should not fail for a restart they happened to meet.
    let patience = tokio::time::Instant::now() + STARTING_UP_PATIENCE;
    loop {
        match Queue::connect(&url).await {
            Err(e) if e.is_starting_up() && tokio::time::Instant::now() < patience => {
                tokio::time::sleep(std::time::Duration::from_millis(250)).await;
            }
            result => return Ok(result?),
        }
    }
}

/// How long `cleave submit` and `cleave jobs` wait for a server that is starting.
const STARTING_UP_PATIENCE: std::time::Duration = std::time::Duration::from_secs(30);

/// Runs `cleave submit`: every file's bytes into the queue, one job id each.
pub(crate) fn run_submit(args: SubmitArgs) -> anyhow::Result<()> {
    let (config, settings) = with_queue(&args.config)?;
    // Read every file first: nothing is submitted when one of them cannot be read.
    let mut files = Vec::with_capacity(args.models.len());
    for path in &args.models {
        let bytes = cleave::input::read_bytes(path, config.max_input_bytes())
            .with_context(|| path.display().to_string())?;
        let name = path
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .with_context(|| format!("{} is not a file", path.display()))?;
        files.push((path, name, bytes));
    }
    runtime()?.block_on(async {
        let queue = connect(&settings).await?;
        let mut ids = Vec::with_capacity(files.len());
        for (path, name, bytes) in &files {
            let id = queue.submit(name, bytes).await?;
            if !args.json {
                println!("{id}  {}", path.display());
            }
            ids.push(json!({"id": id, "file": path.display().to_string()}));
        }
        if args.json {
            print_json(&json!(ids))?;
        }
        Ok(())
    })
}

/// Runs `cleave jobs`: the queue's jobs, oldest first.
pub(crate) fn run_jobs(args: JobsArgs) -> anyhow::Result<()> {
    let (_, settings) = with_queue(&args.config)?;
    runtime()?.block_on(async {
        let queue = connect(&settings).await?;
        let jobs = queue.jobs(args.state.as_deref()).await?;
        if args.json {
            return print_json(&serde_json::to_value(&jobs)?);
        }
        for j in &jobs {
            println!(
                "{:>6}  {:<8} {:<24} attempts {}  {}{}",
                j.id,
                j.state,
                j.name,
                j.attempts,
                j.worker.as_deref().unwrap_or("-"),
                j.result
                    .as_deref()
                    .map(|r| format!("  → {r}"))
                    .or_else(|| j.reasons.last().map(|r| format!("  ({r})")))
                    .unwrap_or_default()
            );
        }
        Ok(())
    })
}
