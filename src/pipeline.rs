//! The one way a model becomes a result: read → decompose → write the pieces, pictures,
//! record and sheet → slice (when asked) → publish `out/<name>/`, whole or not at all.
//!
//! `cleave decompose` (one model or a batch), `cleave verify` and the daemon all call
//! [`run`]; what differs between them (where results go next, how a failure is told)
//! stays with them.

use std::path::{Path, PathBuf};

use crate::decompose::{DecomposeConfig, DecomposeError, Decomposition, decompose};
use crate::input::{InputError, Repair, parse_model_with, read_bytes};
use crate::mesh::Mesh;
use crate::report::{ReportError, piece_file, record_slicing, write_files};
use crate::slicer::{Original, Sliced, Slicer, SlicingError, SlicingOptions, slice_result};

/// How far a search has got, as [`Event::Search`] reports it.
pub use crate::search::Progress;

/// Where a model comes from.
#[derive(Clone, Copy, Debug)]
pub enum Source<'a> {
    /// A file on disk.
    File(&'a Path),
    /// Bytes held in memory (the bundled sample), with the file name they stand for.
    Bytes {
        /// The name recorded as the source file.
        name: &'a str,
        /// The file's content.
        bytes: &'a [u8],
    },
}

impl Source<'_> {
    /// The path recorded as the source (a bare name for bytes).
    fn path(&self) -> &Path {
        match self {
            Source::File(path) => path,
            Source::Bytes { name, .. } => Path::new(name),
        }
    }
}

/// How the result is sliced, when it is.
#[derive(Clone, Copy, Debug)]
pub struct SliceWith<'a> {
    /// The slicer.
    pub slicer: &'a Slicer,
    /// Plates, verification.
    pub options: &'a SlicingOptions,
    /// A failed slicing fails the run ([`PipelineError::Slice`], the result published
    /// without G-code); otherwise the result is published and says why.
    pub required: bool,
}

/// One model to turn into a result.
pub struct Request<'a> {
    /// The model.
    pub source: Source<'a>,
    /// The result goes to `out/<name>/`.
    pub out: &'a Path,
    /// The result folder's name (see [`crate::names::result_name`]).
    pub name: &'a str,
    /// The decomposition's settings, given the input's bytes (a daemon may derive the
    /// seed from them).
    pub configure: &'a dyn Fn(&[u8]) -> DecomposeConfig,
    /// Slice the result before publishing it.
    pub slicing: Option<SliceWith<'a>>,
    /// Replace an existing result of the same name (else it is refused at once).
    pub replace: bool,
    /// Largest input read (bytes).
    pub max_input_bytes: u64,
    /// Whether a model that is not a closed solid as it comes is repaired.
    pub repair: Repair,
}

/// The steps of a run, in order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stage {
    /// Reading and checking the model.
    Read,
    /// Searching for cuts and cutting the model.
    Decompose,
    /// Writing the pieces, pictures, record and sheet.
    Write,
    /// Slicing the pieces.
    Slice,
    /// Putting the result in its place.
    Publish,
}

impl Stage {
    /// Its name, as logs and progress lines say it.
    pub fn name(self) -> &'static str {
        match self {
            Stage::Read => "reading",
            Stage::Decompose => "decomposing",
            Stage::Write => "writing",
            Stage::Slice => "slicing",
            Stage::Publish => "publishing",
        }
    }
}

/// What a run reports while it works.
#[derive(Clone, Copy, Debug)]
pub enum Event {
    /// A stage began.
    Stage(Stage),
    /// The search advanced.
    Search(Progress),
}

/// How slicing went for a published result.
#[derive(Clone, Debug, PartialEq)]
pub enum SliceOutcome {
    /// No slicing was asked for.
    Off,
    /// Every piece (and plate) has its G-code.
    Done(Box<Sliced>),
    /// The slicer failed; the result has no G-code and its record says why.
    Failed(String),
}

impl SliceOutcome {
    /// `off`, `ok` or `failed (reason)`, as logs and the status file say it.
    pub fn summary(&self) -> String {
        match self {
            SliceOutcome::Off => "off".to_owned(),
            SliceOutcome::Done(_) => "ok".to_owned(),
            SliceOutcome::Failed(reason) => format!("failed ({reason})"),
        }
    }
}

/// A result in its place.
#[derive(Debug)]
pub struct Published {
    /// `out/<name>/`.
    pub dir: PathBuf,
    /// What the decomposition found.
    pub decomposition: Decomposition,
    /// How slicing went.
    pub slicing: SliceOutcome,
}

/// Why a run failed, by the stage that failed.
#[derive(Debug, thiserror::Error)]
pub enum PipelineError {
    /// The result exists and replacing it was not asked for (checked before reading).
    #[error("{} already exists (pass --force to replace it)", .0.display())]
    Exists(PathBuf),
    /// The model could not be read or is not a printable solid.
    #[error("{0}")]
    Read(#[from] InputError),
    /// The search or the cut failed.
    #[error("{0}")]
    Decompose(#[from] DecomposeError),
    /// No decomposition keeps every constraint; the attempted result is published in
    /// `dir` for inspection, and its record says `feasible: false`.
    #[error("{reason} (the attempted result is in {})", dir.display())]
    Infeasible {
        /// Where the attempted result is.
        dir: PathBuf,
        /// Which constraint the closest decomposition breaks.
        reason: crate::decompose::Infeasible,
    },
    /// The result could not be written.
    #[error("cannot write the result: {0}")]
    Write(ReportError),
    /// Slicing was required and failed, or the disk filled up while slicing.
    #[error("{source}")]
    Slice {
        /// Where the result was published without G-code (`None` when the disk is full
        /// and nothing was published).
        dir: Option<PathBuf>,
        /// Why slicing failed.
        source: SlicingError,
    },
    /// The complete result could not be put in its place.
    #[error("cannot publish the result to {}: {source}", path.display())]
    Publish {
        /// The place.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
}

impl PipelineError {
    /// The stage that failed.
    pub fn stage(&self) -> Stage {
        match self {
            PipelineError::Exists(_) | PipelineError::Read(_) => Stage::Read,
            PipelineError::Decompose(_) | PipelineError::Infeasible { .. } => Stage::Decompose,
            PipelineError::Write(_) => Stage::Write,
            PipelineError::Slice { .. } => Stage::Slice,
            PipelineError::Publish { .. } => Stage::Publish,
        }
    }

    /// Whether the failure is the disk being full, which passes once space is freed:
    /// the input is fine and the run is worth retrying.
    pub fn is_out_of_space(&self) -> bool {
        let io = match self {
            PipelineError::Write(ReportError::Io { source, .. }) => source,
            PipelineError::Slice { source, .. } => return source.is_out_of_space(),
            PipelineError::Publish { source, .. } => source,
            _ => return false,
        };
        is_out_of_space(io)
    }
}

pub use crate::atomic::is_out_of_space;

/// Runs one model through every stage and publishes `out/<name>/`.
pub fn run(
    request: &Request<'_>,
    events: &mut dyn FnMut(Event),
) -> Result<Published, PipelineError> {
    let target = request.out.join(request.name);
    if target.exists() && !request.replace {
        return Err(PipelineError::Exists(target));
    }
    events(Event::Stage(Stage::Read));
    let bytes: std::borrow::Cow<'_, [u8]> = match request.source {
        Source::File(path) => read_bytes(path, request.max_input_bytes)?.into(),
        Source::Bytes { bytes, .. } => bytes.into(),
    };
    let config = (request.configure)(&bytes);
    let file_name = request.source.path().file_name().unwrap_or_default();
    let model = parse_model_with(&bytes, &file_name.to_string_lossy(), request.repair)?;
    drop(bytes);
    let mesh = model.mesh;

    events(Event::Stage(Stage::Decompose));
    let mut d = decompose(&mesh, &config, &mut |p| events(Event::Search(p)))?;
    d.source.repair = model.repair;

    events(Event::Stage(Stage::Write));
    let write_error = |e: std::io::Error, path: &Path| {
        PipelineError::Write(ReportError::Io {
            path: path.to_path_buf(),
            source: e,
        })
    };
    std::fs::create_dir_all(request.out).map_err(|e| write_error(e, request.out))?;
    crate::atomic::remove_stale(&target, "partial");
    let staged = crate::atomic::temporary_beside(&target, "partial");
    let built = build(request, &staged, &d, &config, &mesh, events);
    let slicing = match built {
        Ok(slicing) => slicing,
        Err(e) => {
            let _ = std::fs::remove_dir_all(&staged);
            return Err(e);
        }
    };

    events(Event::Stage(Stage::Publish));
    if let Err(source) = crate::atomic::replace_dir(&staged, &target) {
        let _ = std::fs::remove_dir_all(&staged);
        return Err(PipelineError::Publish {
            path: target,
            source,
        });
    }
    if let Some(reason) = d.infeasible(&config) {
        return Err(PipelineError::Infeasible {
            dir: target,
            reason,
        });
    }
    match slicing {
        Err(source) => Err(PipelineError::Slice {
            dir: Some(target),
            source,
        }),
        Ok(slicing) => Ok(Published {
            dir: target,
            decomposition: d,
            slicing,
        }),
    }
}

/// Fills the staging folder: the result's files, then its G-code when asked for (not
/// for an infeasible result, whose pieces do not fit the printer anyway).
///
/// The inner `Err` is a required slicing that failed: the result is still complete.
fn build(
    request: &Request<'_>,
    staged: &Path,
    d: &Decomposition,
    config: &DecomposeConfig,
    mesh: &Mesh,
    events: &mut dyn FnMut(Event),
) -> Result<Result<SliceOutcome, SlicingError>, PipelineError> {
    write_files(staged, request.name, request.source.path(), d, config)
        .map_err(PipelineError::Write)?;
    let Some(slicing) = request.slicing.filter(|_| d.feasible) else {
        return Ok(Ok(SliceOutcome::Off));
    };
    events(Event::Stage(Stage::Slice));
    let files: Vec<String> = (0..d.pieces.len())
        .map(|i| piece_file(request.name, i))
        .collect();
    let original = Original {
        mesh,
        pose: &config.objective.pose,
    };
    let outcome = slice_result(
        staged,
        request.name,
        &files,
        &d.connectors
            .pins
            .iter()
            .map(|p| (crate::report::pin_file(p), p.count))
            .collect::<Vec<_>>(),
        Some(original),
        slicing.slicer,
        slicing.options,
    );
    record_slicing(staged, outcome.as_ref()).map_err(PipelineError::Write)?;
    Ok(match outcome {
        Ok(sliced) => Ok(SliceOutcome::Done(Box::new(sliced))),
        Err(e) if e.is_out_of_space() => {
            return Err(PipelineError::Slice {
                dir: None,
                source: e,
            });
        }
        Err(e) if slicing.required => Err(e),
        Err(e) => Ok(SliceOutcome::Failed(e.to_string())),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn request<'a>(
        source: Source<'a>,
        out: &'a Path,
        configure: &'a dyn Fn(&[u8]) -> DecomposeConfig,
    ) -> Request<'a> {
        Request {
            source,
            out,
            name: "m",
            configure,
            slicing: None,
            replace: false,
            max_input_bytes: crate::input::DEFAULT_MAX_INPUT_BYTES,
            repair: Repair::Allowed,
        }
    }

    #[test]
    fn an_existing_result_is_refused_before_the_input_is_read() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir(dir.path().join("m")).unwrap();
        let configure = |_: &[u8]| DecomposeConfig::default();
        let missing = dir.path().join("no-such.stl");
        let e = run(
            &request(Source::File(&missing), dir.path(), &configure),
            &mut |_| {},
        )
        .unwrap_err();
        assert!(matches!(e, PipelineError::Exists(_)), "{e}");
        assert_eq!(e.stage(), Stage::Read);
    }

    #[test]
    fn each_failure_names_its_stage_and_leaves_nothing_behind() {
        let dir = tempfile::tempdir().unwrap();
        let out = dir.path().join("out");
        let configure = |_: &[u8]| DecomposeConfig::default();
        let mut stages = Vec::new();
        let bad = Source::Bytes {
            name: "bad.stl",
            bytes: b"solid x\nfacet nonsense\n",
        };
        let e = run(&request(bad, &out, &configure), &mut |e| {
            if let Event::Stage(s) = e {
                stages.push(s)
            }
        })
        .unwrap_err();
        assert!(matches!(e, PipelineError::Read(InputError::Stl(_))), "{e}");
        assert_eq!(stages, [Stage::Read]);
        assert!(
            !out.exists(),
            "nothing is written for a file that cannot be read"
        );
    }
}
