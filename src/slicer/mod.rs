//! Turning meshes into G-code with an external slicer (PrusaSlicer's command line), and
//! reading back what the G-code says: filament, support material, print time.
//!
//! The slicer is run as a program with an argument list, never through a shell, so a
//! file name can hold any character. Placeholders stand for whole arguments:
//!
//! | placeholder | becomes                                                              |
//! |-------------|----------------------------------------------------------------------|
//! | `{input}`   | the STL to slice                                                     |
//! | `{output}`  | the G-code file to write (a temporary name, renamed once complete)   |
//! | `{config}`  | the profile (`.ini`), or one cleave writes for the build volume      |
//! | `{support}` | `--support-material` or `--no-support-material`                      |
//!
//! Knows nothing of decompositions: [`slice_result`] takes a result folder and its
//! piece files, and decides what is sliced.

mod gcode_stats;
mod plate;
mod result;
mod run;

use std::path::{Path, PathBuf};
use std::time::Duration;

use glam::DVec3;

pub use gcode_stats::{GcodeStats, GcodeStatsError, gcode_stats, gcode_stats_file};
pub use plate::{Placement, Plate, arrange, plate_mesh};
pub use result::{
    DEFAULT_PLATE_GAP_MM, GCODE_DIR, Original, PieceGcode, PlateGcode, Sliced, SlicingError,
    SlicingOptions, SupportSaving, slice_result,
};
pub use run::stop_all;

/// The placeholders an argument may be.
pub const PLACEHOLDERS: [&str; 4] = ["{input}", "{output}", "{config}", "{support}"];

/// The placeholders every argument list needs: without them cleave cannot say what to
/// slice or where to. (Without `{support}` its flags go before `{input}`.)
pub const REQUIRED_PLACEHOLDERS: [&str; 2] = ["{input}", "{output}"];

/// How to run the slicer.
#[derive(Clone, Debug, PartialEq)]
pub struct Slicer {
    /// The program: a path, or a name looked up on `PATH`.
    pub executable: PathBuf,
    /// Its arguments, placeholders included (see the module doc).
    pub arguments: Vec<String>,
    /// A PrusaSlicer profile; `None` has cleave write one for `build_volume`.
    pub profile: Option<PathBuf>,
    /// A slice taking longer is stopped and counts as failed.
    pub timeout: Duration,
    /// The printer's build volume (x, y, z in mm): the bed cleave plans plates for.
    pub build_volume: DVec3,
}

impl Default for Slicer {
    fn default() -> Self {
        Slicer {
            executable: PathBuf::from("prusa-slicer"),
            arguments: default_arguments(),
            profile: None,
            timeout: Duration::from_secs(300),
            build_volume: DVec3::new(250.0, 210.0, 210.0),
        }
    }
}

/// PrusaSlicer's arguments for one slice.
pub fn default_arguments() -> Vec<String> {
    [
        "--export-gcode",
        "--load",
        "{config}",
        "{support}",
        "--loglevel",
        "1",
        "--output",
        "{output}",
        "{input}",
    ]
    .map(String::from)
    .to_vec()
}

/// What is wrong with an argument list.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ArgumentsError {
    /// A placeholder inside a longer argument: cleave substitutes whole arguments only.
    #[error("{argument:?}: a placeholder must be a whole argument")]
    Embedded {
        /// The argument.
        argument: String,
    },
    /// Braces that are not a known placeholder.
    #[error(
        "{argument:?} is not a placeholder (known: {{input}}, {{output}}, {{config}}, {{support}})"
    )]
    Unknown {
        /// The argument.
        argument: String,
    },
    /// A placeholder the list must have.
    #[error("the arguments lack {0}")]
    Missing(&'static str),
}

/// Checks an argument list: placeholders only as whole arguments, the required ones
/// present, and `{config}` too when there is a `profile` (else it would be ignored).
pub fn check_arguments(arguments: &[String], profile: bool) -> Result<(), ArgumentsError> {
    for a in arguments {
        if PLACEHOLDERS.contains(&a.as_str()) {
            continue;
        }
        let looks_like = |s: &str| s.starts_with('{') && s.ends_with('}') && !s.contains(' ');
        if looks_like(a) {
            return Err(ArgumentsError::Unknown {
                argument: a.clone(),
            });
        }
        if PLACEHOLDERS.iter().any(|p| a.contains(p)) {
            return Err(ArgumentsError::Embedded {
                argument: a.clone(),
            });
        }
    }
    let needed = REQUIRED_PLACEHOLDERS
        .iter()
        .chain(profile.then_some(&"{config}"));
    for &p in needed {
        if !arguments.iter().any(|a| a == p) {
            return Err(ArgumentsError::Missing(p));
        }
    }
    Ok(())
}

/// One slice to run.
#[derive(Clone, Copy, Debug)]
pub struct SliceJob<'a> {
    /// The STL.
    pub input: &'a Path,
    /// Where the G-code goes; nothing is there unless the slice succeeds.
    pub output: &'a Path,
    /// Generate support material.
    pub support: bool,
    /// A bed at least this large (x, y, z in mm) for a model that does not fit the
    /// printer (the uncut original, sliced only to be measured).
    pub oversize_bed: Option<DVec3>,
}

/// Why a slice failed.
#[derive(Debug, thiserror::Error)]
pub enum SliceError {
    /// The program is not there.
    #[error("the slicer {} is not installed (install prusa-slicer, or set [slicer] executable)", .0.display())]
    Missing(PathBuf),
    /// The program could not be started.
    #[error("cannot start the slicer {}: {source}", path.display())]
    Start {
        /// The program.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// It exited with an error.
    #[error("the slicer failed with exit code {code}: {reason}")]
    Failed {
        /// Its exit code.
        code: i32,
        /// What it said last.
        reason: String,
    },
    /// A signal ended it (PrusaSlicer aborts when a part does not fit the bed).
    #[error("the slicer was killed by signal {signal}: {reason}")]
    Killed {
        /// The signal.
        signal: i32,
        /// What it said last.
        reason: String,
    },
    /// Waiting for it failed.
    #[error("lost track of the slicer: {0}")]
    Lost(std::io::Error),
    /// It ran past the timeout and was stopped.
    #[error("the slicer took longer than {0} s and was stopped")]
    TimedOut(f64),
    /// It said it succeeded but left no G-code.
    #[error("the slicer exited successfully but wrote no G-code")]
    NoOutput,
    /// What it wrote is not G-code cleave can read.
    #[error("cannot read the slicer's G-code: {0}")]
    Gcode(#[from] GcodeStatsError),
    /// A file of cleave's own could not be written.
    #[error("cannot write {}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
}

impl Slicer {
    /// Slices `job.input` into `job.output` and reads the result.
    ///
    /// The slicer works in a private hidden folder beside `job.output` (PrusaSlicer
    /// writes `<output>.tmp` and renames it, and a profile may be generated there); its
    /// G-code is renamed to `job.output` only once the slicer has succeeded and the
    /// G-code reads back, and the folder is removed whatever happens.
    pub fn slice(&self, job: &SliceJob<'_>) -> Result<GcodeStats, SliceError> {
        let work = crate::atomic::temporary_beside(job.output, "slicing");
        let io = |path: &Path| {
            let path = path.to_path_buf();
            move |source| SliceError::Io { path, source }
        };
        std::fs::create_dir(&work).map_err(io(&work))?;
        let outcome = (|| {
            let partial = work.join("out.gcode");
            let config = match &self.profile {
                Some(profile) => profile.clone(),
                None => {
                    let path = work.join("profile.ini");
                    let bed = job
                        .oversize_bed
                        .map_or(self.build_volume, |b| b.max(self.build_volume));
                    std::fs::write(&path, generated_profile(bed)).map_err(io(&path))?;
                    path
                }
            };
            let mut mode = vec![if job.support {
                "--support-material".to_owned()
            } else {
                "--no-support-material".to_owned()
            }];
            if let (Some(bed), Some(_)) = (job.oversize_bed, &self.profile) {
                // A user's profile has its own bed: widen it on the command line, which
                // PrusaSlicer lets override what `--load` read.
                mode.extend(bed_arguments(bed.max(self.build_volume)));
            }
            let arguments = expand(&self.arguments, job.input, &partial, &config, &mode);
            run::run(&self.executable, &arguments, self.timeout)?;
            if std::fs::metadata(&partial).map_or(true, |m| m.len() == 0) {
                return Err(SliceError::NoOutput);
            }
            let stats = gcode_stats_file(&partial)?;
            std::fs::rename(&partial, job.output).map_err(io(job.output))?;
            Ok(stats)
        })();
        let _ = std::fs::remove_dir_all(&work);
        outcome
    }

    /// The bed plates are laid out on (x, y in mm): the build volume, or the smaller
    /// rectangle a profile's `bed_shape` holds, since the profile is what slices.
    pub fn bed(&self) -> [f64; 2] {
        let build = [self.build_volume.x, self.build_volume.y];
        let Some(text) = self
            .profile
            .as_ref()
            .and_then(|p| std::fs::read_to_string(p).ok())
        else {
            return build;
        };
        match profile_bed(&text) {
            Some([x, y]) => [x.min(build[0]), y.min(build[1])],
            None => build,
        }
    }

    /// The slicer's name and version, as it reports it (`--help`'s first line), for the record.
    pub fn version(&self) -> Result<String, SliceError> {
        // `--help` answers at once; a program that does not is as good as missing.
        let timeout = self.timeout.min(Duration::from_secs(20));
        let line = run::first_line(&self.executable, &["--help".to_owned()], timeout)?;
        // "PrusaSlicer-2.5.0+UNKNOWN based on Slic3r (with GUI support)"
        Ok(match line.split_once(" based on ") {
            Some((name, _)) => name.to_owned(),
            None => line,
        })
    }
}

/// Substitutes the placeholders; `{support}` stands for all of `mode`, which goes
/// before the first `{input}` when the list lacks `{support}`.
fn expand(
    arguments: &[String],
    input: &Path,
    output: &Path,
    config: &Path,
    mode: &[String],
) -> Vec<std::ffi::OsString> {
    let mut mode_placed = !arguments.iter().any(|a| a == "{support}");
    let mut out = Vec::with_capacity(arguments.len() + mode.len());
    for a in arguments {
        match a.as_str() {
            "{input}" => {
                if mode_placed {
                    out.extend(mode.iter().map(Into::into));
                    mode_placed = false;
                }
                out.push(input.as_os_str().to_owned());
            }
            "{output}" => out.push(output.as_os_str().to_owned()),
            "{config}" => out.push(config.as_os_str().to_owned()),
            "{support}" => out.extend(mode.iter().map(Into::into)),
            _ => out.push(a.into()),
        }
    }
    out
}

/// The size of the rectangle a profile's `bed_shape = 0x0,250x0,250x210,0x210` spans.
fn profile_bed(ini: &str) -> Option<[f64; 2]> {
    let value = ini.lines().find_map(|l| {
        let (key, value) = l.split_once('=')?;
        (key.trim() == "bed_shape").then(|| value.trim())
    })?;
    let mut lo = [f64::INFINITY; 2];
    let mut hi = [f64::NEG_INFINITY; 2];
    for corner in value.split(',') {
        let (x, y) = corner.split_once('x')?;
        let p = [x.trim().parse::<f64>().ok()?, y.trim().parse::<f64>().ok()?];
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    let size = [hi[0] - lo[0], hi[1] - lo[1]];
    size.iter()
        .all(|s| s.is_finite() && *s > 0.0)
        .then_some(size)
}

/// PrusaSlicer's options for a rectangular bed and a height.
fn bed_arguments(bed: DVec3) -> [String; 4] {
    [
        "--bed-shape".to_owned(),
        format!("0x0,{x}x0,{x}x{y},0x{y}", x = bed.x, y = bed.y),
        "--max-print-height".to_owned(),
        bed.z.to_string(),
    ]
}

/// The profile used without one of the user's: PrusaSlicer's defaults, except the bed,
/// and what a common Marlin printer with a 0.4 mm nozzle and PLA needs.
fn generated_profile(bed: DVec3) -> String {
    format!(
        "# written by cleave for one slice\n\
         bed_shape = 0x0,{x}x0,{x}x{y},0x{y}\n\
         max_print_height = {z}\n\
         gcode_flavor = marlin2\n\
         nozzle_diameter = 0.4\n\
         filament_diameter = 1.75\n\
         layer_height = 0.2\n\
         first_layer_height = 0.2\n\
         temperature = 210\n\
         first_layer_temperature = 215\n\
         bed_temperature = 60\n\
         first_layer_bed_temperature = 60\n\
         start_gcode = G28 ; home all axes\\nG1 Z5 F5000 ; lift nozzle\\n\n\
         end_gcode = M104 S0 ; hotend off\\nM140 S0 ; bed off\\nG28 X0 ; home X\\nM84 ; motors off\\n\n",
        x = bed.x,
        y = bed.y,
        z = bed.z
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(list: &[&str]) -> Vec<String> {
        list.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn the_default_arguments_are_valid() {
        assert_eq!(check_arguments(&default_arguments(), true), Ok(()));
    }

    #[test]
    fn placeholders_must_be_whole_known_and_present() {
        assert_eq!(
            check_arguments(
                &args(&["-o", "out/{output}", "{input}", "{support}"]),
                false
            ),
            Err(ArgumentsError::Embedded {
                argument: "out/{output}".into()
            })
        );
        assert_eq!(
            check_arguments(&args(&["{inptu}", "{output}", "{support}"]), false),
            Err(ArgumentsError::Unknown {
                argument: "{inptu}".into()
            })
        );
        assert_eq!(
            check_arguments(&args(&["{input}", "{output}"]), false),
            Ok(())
        );
        assert_eq!(
            check_arguments(&args(&["{input}", "{output}"]), true),
            Err(ArgumentsError::Missing("{config}"))
        );
        assert_eq!(
            check_arguments(&args(&["{output}", "{support}"]), false),
            Err(ArgumentsError::Missing("{input}"))
        );
    }

    #[test]
    fn expansion_keeps_every_path_one_argument() {
        let input = Path::new("/tmp/a model; rm -rf ~.stl");
        let out = expand(
            &default_arguments(),
            input,
            Path::new("/o/x y.gcode"),
            Path::new("/p.ini"),
            &["--support-material".into(), "--bed-shape".into()],
        );
        let out: Vec<String> = out
            .iter()
            .map(|s| s.to_string_lossy().into_owned())
            .collect();
        assert_eq!(
            out,
            args(&[
                "--export-gcode",
                "--load",
                "/p.ini",
                "--support-material",
                "--bed-shape",
                "--loglevel",
                "1",
                "--output",
                "/o/x y.gcode",
                "/tmp/a model; rm -rf ~.stl",
            ])
        );
    }

    #[test]
    fn a_profiles_bed_is_read_back() {
        assert_eq!(
            profile_bed("layer_height = 0.2\nbed_shape = 0x0,250x0,250x210,0x210\n"),
            Some([250.0, 210.0])
        );
        assert_eq!(
            profile_bed("bed_shape = -5x-5,180x-5,180x180,-5x180"),
            Some([185.0, 185.0])
        );
        assert_eq!(profile_bed("bed_shape = nonsense"), None);
        assert_eq!(profile_bed("layer_height = 0.2"), None);
    }

    #[test]
    fn without_support_placeholder_the_flags_go_before_the_input() {
        let out = expand(
            &args(&["-g", "{input}", "-o", "{output}"]),
            Path::new("a.stl"),
            Path::new("a.gcode"),
            Path::new("p.ini"),
            &["--no-support-material".into()],
        );
        assert_eq!(
            out,
            ["-g", "--no-support-material", "a.stl", "-o", "a.gcode"]
        );
    }

    #[test]
    fn the_generated_profile_describes_the_bed() {
        let text = generated_profile(DVec3::new(250.0, 210.0, 205.5));
        assert!(text.contains("bed_shape = 0x0,250x0,250x210,0x210\n"));
        assert!(text.contains("max_print_height = 205.5\n"));
    }
}
