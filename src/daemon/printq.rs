//! The print queue's files: each plate waits in `print/<id>/`, and the marker
//! `.started` records which printer it went to *before* the first byte or the upload.
//!
//! That order is what makes a plate print exactly once. A restart reads the markers:
//! a plate without one never left and is queued again; a plate with one may be on a
//! printer, so it is never sent again on its own. A serial printer cannot be asked, so
//! such a plate goes to `failed/` saying which printer; a print host is asked what
//! became of it ([`crate::daemon::farm`]).

use std::path::Path;

use serde::{Deserialize, Serialize};

use super::claim::{Job, claimed_folders, unix_now};
use super::folders::{FolderError, Folders, at, write_atomic};

/// The marker of a plate that may have reached a printer: a [`Dispatch`] in JSON
/// (empty when an earlier version wrote it: its one serial printer).
pub const STARTED: &str = ".started";
/// The marker of a plate sliced from a dropped model, which only printers with
/// `auto_print` take.
pub const FROM_MODEL: &str = ".plate";

/// A G-code file waiting for a printer.
#[derive(Clone, Debug, PartialEq)]
pub struct Plate {
    /// Its folder in `print/`.
    pub job: Job,
    /// The largest X, Y, Z its extrusion reaches (mm), which a printer must hold.
    pub extent_mm: [f64; 3],
    /// Sliced from a dropped model (rather than dropped as `.gcode`).
    pub from_model: bool,
}

impl Plate {
    /// Reads the plate's G-code to find what it needs; the reason when it is not
    /// G-code that can be printed.
    pub fn read(job: Job) -> Result<Plate, String> {
        // Read without its path: the folder in print/ means nothing to a user.
        let file =
            std::fs::File::open(job.input()).map_err(|e| format!("cannot read the G-code: {e}"))?;
        let stats = crate::slicer::gcode_stats(std::io::BufReader::with_capacity(1 << 16, file))
            .map_err(|e| e.to_string())?;
        let from_model = job.dir.join(FROM_MODEL).exists();
        Ok(Plate {
            extent_mm: stats.extent_mm.unwrap_or([0.0; 3]),
            from_model,
            job,
        })
    }

    /// Whether a printer with this build volume holds it.
    pub fn fits(&self, build_volume_mm: [f64; 3]) -> bool {
        // Slicers round, and a skirt may touch the edge.
        const SLACK_MM: f64 = 0.5;
        self.extent_mm
            .iter()
            .zip(build_volume_mm)
            .all(|(e, v)| *e <= v + SLACK_MM)
    }

    /// Its size, for messages ("120 × 95 × 12 mm").
    pub fn size(&self) -> String {
        let [x, y, z] = self.extent_mm;
        format!("{x:.0} × {y:.0} × {z:.0} mm")
    }
}

/// Where a plate went, written before anything went there.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Dispatch {
    /// The printer's name; `None` from a marker an earlier version wrote.
    pub printer: Option<String>,
    /// The name it has on a print host.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub upload: Option<String>,
    /// When (Unix time, s).
    pub unix_s: f64,
}

impl Dispatch {
    /// A dispatch to `printer` now.
    pub fn now(printer: &str, upload: Option<String>) -> Dispatch {
        Dispatch {
            printer: Some(printer.to_owned()),
            upload,
            unix_s: unix_now_f64(),
        }
    }
}

/// Seconds since the Unix epoch, with their fraction.
pub fn unix_now_f64() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(unix_now() as f64, |d| d.as_secs_f64())
}

/// Records that `job` goes to a printer, durably, before it does.
pub fn mark_started(job: &Job, dispatch: &Dispatch) -> Result<(), FolderError> {
    let text = serde_json::to_vec(dispatch).unwrap_or_default();
    write_atomic(&job.dir.join(STARTED), &text)
}

/// Takes the record back: nothing reached the printer after all.
pub fn unmark_started(job: &Job) -> Result<(), FolderError> {
    let path = job.dir.join(STARTED);
    match std::fs::remove_file(&path) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => Err(at(&path)(e)),
        _ => Ok(()),
    }
}

/// Marks a folder in `print/` as a plate of a dropped model (before its file is in it).
pub fn mark_from_model(dir: &Path) -> Result<(), FolderError> {
    write_atomic(&dir.join(FROM_MODEL), b"")
}

/// What an earlier run left in `print/`.
#[derive(Debug, PartialEq)]
pub enum Left {
    /// Never dispatched: queue it again.
    Waiting(Job),
    /// Dispatched: it may be on the printer.
    Dispatched(Job, Dispatch),
}

/// The plates an earlier run left in `print/`, oldest first; empty folders go.
pub fn recover(folders: &Folders) -> Result<Vec<Left>, FolderError> {
    let mut left = Vec::new();
    for (dir, id, name) in claimed_folders(&folders.print)? {
        let Some(name) = name else {
            std::fs::remove_dir_all(&dir).map_err(at(&dir))?;
            continue;
        };
        let job = Job { id, dir, name };
        let marker = job.dir.join(STARTED);
        match std::fs::read(&marker) {
            Ok(bytes) => {
                let dispatch = serde_json::from_slice(&bytes).unwrap_or(Dispatch {
                    printer: None,
                    upload: None,
                    unix_s: 0.0,
                });
                left.push(Left::Dispatched(job, dispatch));
            }
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => left.push(Left::Waiting(job)),
            Err(e) => return Err(at(&marker)(e)),
        }
    }
    Ok(left)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A daemon root with these prints claimed in `print/`, oldest first, each with
    /// its `.started` marker's content if dispatched.
    fn root_with(prints: &[(&str, Option<&str>)]) -> (tempfile::TempDir, Folders) {
        let dir = tempfile::tempdir().unwrap();
        let folders = Folders::new(dir.path());
        folders.create().unwrap();
        for (i, (name, started)) in prints.iter().enumerate() {
            let job = folders.print.join(format!("0000{i}-job"));
            std::fs::create_dir(&job).unwrap();
            std::fs::write(job.join(name), format!("G1 X{i} E1\n")).unwrap();
            if let Some(marker) = started {
                std::fs::write(job.join(STARTED), marker).unwrap();
            }
        }
        (dir, folders)
    }

    #[test]
    fn undispatched_plates_come_back_in_order_and_dispatched_ones_say_where() {
        let marker = serde_json::to_string(&Dispatch::now("mk3-a", None)).unwrap();
        let (_dir, folders) = root_with(&[
            ("c.gcode", None),
            ("a.gcode", Some(&marker)),
            ("b.gcode", None),
            ("old.gcode", Some("")),
        ]);
        let left = recover(&folders).unwrap();
        let summary: Vec<(String, Option<Option<String>>)> = left
            .iter()
            .map(|l| match l {
                Left::Waiting(j) => (j.name.clone(), None),
                Left::Dispatched(j, d) => (j.name.clone(), Some(d.printer.clone())),
            })
            .collect();
        assert_eq!(
            summary,
            [
                ("c.gcode".to_owned(), None),
                ("a.gcode".to_owned(), Some(Some("mk3-a".to_owned()))),
                ("b.gcode".to_owned(), None),
                // An earlier version's empty marker: dispatched, printer unknown.
                ("old.gcode".to_owned(), Some(None)),
            ]
        );
    }

    #[test]
    fn an_empty_print_folder_is_removed() {
        let (_dir, folders) = root_with(&[]);
        std::fs::create_dir(folders.print.join("00000-empty")).unwrap();
        assert!(recover(&folders).unwrap().is_empty());
        assert_eq!(std::fs::read_dir(&folders.print).unwrap().count(), 0);
    }

    #[test]
    fn a_plate_fits_a_printer_that_holds_its_extrusion() {
        let (_dir, folders) = root_with(&[("p.gcode", None)]);
        let Left::Waiting(job) = recover(&folders).unwrap().remove(0) else {
            panic!()
        };
        std::fs::write(
            job.input(),
            "G1 Z0.2\nG1 X10 Y10\nG1 X150 Y80 E5\nG1 Z30\nG1 X150 Y90 E6\n",
        )
        .unwrap();
        let plate = Plate::read(job.clone()).unwrap();
        assert_eq!(plate.extent_mm, [150.0, 90.0, 30.0]);
        assert!(plate.fits([250.0, 210.0, 210.0]));
        assert!(plate.fits([150.0, 90.0, 30.0]));
        assert!(!plate.fits([120.0, 120.0, 120.0]));
        assert!(!plate.fits([200.0, 200.0, 20.0]));
        assert!(!plate.from_model);
        std::fs::write(job.input(), "solid cube\nfacet normal 0 0 1\n").unwrap();
        let e = Plate::read(job).unwrap_err();
        assert!(e.starts_with("not G-code"), "{e}");
    }
}
