//! One claimed job of the shared queue, on a blocking thread: its input decomposed
//! (and sliced) in a scratch folder under the root, the result published into the
//! shared outbox. The database is not touched here: the caller ends the job with
//! what this returns.

use std::path::{Path, PathBuf};
use std::time::Instant;

use super::super::job::Done;
use crate::pipeline::{PipelineError, Progress, Source};
use crate::queue::{Claimed, already_published};
use crate::settings::Config;

/// How a claimed job's work ended.
#[derive(Debug)]
pub enum Worked {
    /// The result is in the shared outbox.
    Done(Box<Done>),
    /// A result of this job was there already (an earlier attempt published it before
    /// its worker stopped): nothing was computed again.
    Published(PathBuf),
    /// The file places several separate models: each is to be a job of its own.
    Split(Vec<(String, Vec<u8>)>),
    /// The input cannot be made into a result; running it again fails the same way.
    Failed(String),
    /// The job could not be ended for a cause outside its input (a full disk, the
    /// outbox failing): worth another attempt, on this worker or another.
    Retry(String),
}

/// The file name a job's input is read as: its last path part, so that a name in the
/// database can never point outside the folders it is used in.
fn input_name(job: &Claimed) -> String {
    Path::new(&job.name)
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .filter(|n| !n.is_empty())
        .unwrap_or_else(|| "model.stl".to_owned())
}

/// The name the job's result folder is published under (after its id).
fn result_name(job: &Claimed) -> String {
    crate::names::result_name_of(Path::new(&input_name(job)))
}

/// Runs `job`, building in `scratch` (a folder of its own, removed after) and
/// publishing into `outbox`.
pub fn run(
    job: &Claimed,
    scratch: &Path,
    outbox: &Path,
    config: &Config,
    progress: &mut dyn FnMut(Progress),
) -> Worked {
    let start = Instant::now();
    let name = input_name(job);
    super::super::claim::crash_on_input(&name);
    let result_name = result_name(job);
    if let Some(target) = already_published(outbox, job.id, &result_name, job.fence) {
        return Worked::Published(target);
    }
    if let Some(models) = split(&name, &job.bytes) {
        return Worked::Split(models);
    }
    let source = Source::Bytes {
        name: &name,
        bytes: &job.bytes,
    };
    let built =
        super::super::job::build(config, source, &scratch.join("out"), &result_name, progress);
    let built = match built {
        Ok(built) => built,
        Err(e) if e.is_out_of_space() => return Worked::Retry(e.to_string()),
        Err(PipelineError::Infeasible { reason, .. }) => return Worked::Failed(reason.to_string()),
        Err(e) => return Worked::Failed(e.to_string()),
    };
    let result = match crate::queue::publish(&built.dir, outbox, job.id, &result_name, job.fence) {
        Ok(result) => result,
        Err(e) => {
            return Worked::Retry(format!(
                "cannot publish into the outbox {}: {e}",
                outbox.display()
            ));
        }
    };
    let d = &built.decomposition;
    Worked::Done(Box::new(Done {
        result,
        original: PathBuf::new(),
        pieces: d.pieces.len(),
        cuts: d.cuts.len(),
        overhang_before_mm2: d.source.overhang_best_pose_mm2,
        overhang_after_mm2: d.overhang_mm2,
        seconds: start.elapsed().as_secs_f64(),
        slicing: built.slicing,
        prints: Vec::new(),
    }))
}

/// Each model of a 3MF that places several, as `<file>-<object>.3mf` with its bytes;
/// `None` for any other input (the pipeline says what is wrong with one it cannot
/// read).
fn split(name: &str, bytes: &[u8]) -> Option<Vec<(String, Vec<u8>)>> {
    let stem = Path::new(name)
        .file_stem()
        .map_or_else(|| name.to_owned(), |s| s.to_string_lossy().into_owned());
    let models = crate::input::split_models(bytes, name).ok().flatten()?;
    Some(
        models
            .into_iter()
            .map(|m| (crate::names::split_model_file(&stem, &m.name), m.bytes))
            .collect(),
    )
}
