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
    /// While slicing, which sends no events, a plain line every few seconds.
    ticker: Option<Ticker>,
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
            ticker: None,
        }
    }

    /// Takes one event of the run.
    pub(crate) fn event(&mut self, event: Event) {
        self.ticker = None;
        match event {
            Event::Stage(stage) => self.stage = Some(stage),
            Event::Search(p) => self.search = Some(p),
        }
        self.show();
        if self.stage == Some(Stage::Slice) && !self.terminal {
            self.ticker = Some(Ticker::start(self.line()));
        }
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
        self.ticker = None;
        if std::mem::take(&mut self.drawn) {
            eprint!("\r\x1b[K");
        }
    }
}

/// Says every few seconds that a step without progress events of its own (a slicer
/// run) is still going; quiet for a step shorter than that. Stops when dropped.
pub(crate) struct Ticker {
    stop: Option<std::sync::mpsc::Sender<()>>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Ticker {
    /// Starts saying `what` (e.g. `bunny: slicing 7 pieces`) with the time elapsed.
    pub(crate) fn start(what: String) -> Ticker {
        let (stop, stopped) = std::sync::mpsc::channel::<()>();
        let start = Instant::now();
        let thread = std::thread::spawn(move || {
            while let Err(std::sync::mpsc::RecvTimeoutError::Timeout) =
                stopped.recv_timeout(PLAIN_EVERY)
            {
                eprintln!("{what}, {:.0} s", start.elapsed().as_secs_f64());
            }
        });
        Ticker {
            stop: Some(stop),
            thread: Some(thread),
        }
    }
}

impl Drop for Ticker {
    fn drop(&mut self) {
        drop(self.stop.take());
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
