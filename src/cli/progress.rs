//! What a long run says while it works: a line rewritten in place on a terminal, and
//! otherwise (a log, a pipe, CI) a plain line every few seconds, so nobody waits a
//! minute in silence.

use std::io::{IsTerminal, Write};
use std::time::{Duration, Instant};

use cleave::pipeline::{Event, Stage};
use cleave::search::Progress;

/// Least time between two plain lines.
const PLAIN_EVERY: Duration = Duration::from_secs(5);

/// Tells one model's progress on stderr.
pub(crate) struct Reporter {
    label: String,
    terminal: bool,
    quiet: bool,
    stage: Option<Stage>,
    search: Option<Progress>,
    last_plain: Instant,
    drawn: bool,
}

impl Reporter {
    /// A reporter for the model named `label`; `quiet` keeps the terminal line away
    /// (`--json`), though plain lines still go to a stderr that is not a terminal.
    pub(crate) fn new(label: impl Into<String>, quiet: bool) -> Reporter {
        Reporter {
            label: label.into(),
            terminal: std::io::stderr().is_terminal(),
            quiet,
            stage: None,
            search: None,
            last_plain: Instant::now(),
            drawn: false,
        }
    }

    /// Takes one event of the run.
    pub(crate) fn event(&mut self, event: Event) {
        match event {
            Event::Stage(stage) => self.stage = Some(stage),
            Event::Search(p) => self.search = Some(p),
        }
        self.show();
    }

    /// The line as it stands.
    pub(crate) fn line(&self) -> String {
        let stage = self.stage.map_or("starting", Stage::name);
        match (&self.search, self.stage) {
            (Some(p), Some(Stage::Decompose)) => {
                let best = p
                    .best_overhang_mm2
                    .map_or("-".into(), |b| format!("{b:.1} mm²"));
                format!(
                    "{}: searching, generation {}/{}, {} evaluations, best overhang {best}",
                    self.label, p.generation, p.planned, p.evaluations
                )
            }
            _ => format!("{}: {stage}", self.label),
        }
    }

    fn show(&mut self) {
        let mut err = std::io::stderr().lock();
        if self.terminal {
            if !self.quiet {
                let _ = write!(err, "\r\x1b[K{}", self.line());
                let _ = err.flush();
                self.drawn = true;
            }
        } else if self.last_plain.elapsed() >= PLAIN_EVERY {
            self.last_plain = Instant::now();
            let _ = writeln!(err, "{}", self.line());
        }
    }

    /// Clears the terminal line before the result is printed.
    pub(crate) fn clear(&mut self) {
        if std::mem::take(&mut self.drawn) {
            eprint!("\r\x1b[K");
        }
    }
}
