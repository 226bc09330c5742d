//! What the firmware does with a command that passed framing: run it for its time, its
//! effects on position, temperatures and modes, its replies, and the faults that count
//! job commands (reset, disconnect, fatal error).

use std::time::{Duration, Instant};

use super::super::gcode::{command_word, is_long, lenient_f64, params, strtol};
use super::super::{Executed, Flavor, is_housekeeping, lock};
use super::{
    DEFAULT_BED, DEFAULT_HOTEND, Firmware, KILLED, LINGER, MARLIN_BANNER, MARLIN_FIRMWARE, Mode,
    RRF_FIRMWARE, Running,
};

impl Firmware {
    pub(super) fn start_command(&mut self, cmd: String, now: Instant) {
        let word = command_word(&cmd);
        if let Mode::Shutdown(reason) = &self.mode {
            if word.as_deref() == Some("M105") {
                self.send_ok("ok T:0");
            } else {
                let line = format!("!! {reason}");
                self.send(&line);
                self.send_ok("ok");
            }
            return;
        }
        if cmd.is_empty() {
            self.send_ok("ok");
            return;
        }
        if word.as_deref() == Some("M112") {
            self.kill(&cmd);
            return;
        }
        let heating = matches!(word.as_deref(), Some("M109" | "M190"));
        if heating {
            // The wait reports the new target while it runs.
            self.set_target(word.as_deref().unwrap_or_default(), &cmd);
        }
        let long = self.faults.busy_commands && word.as_deref().is_some_and(is_long);
        let time = if long {
            self.faults.long_time
        } else {
            self.faults.command_time
        };
        if time.is_zero() {
            self.complete(cmd, now);
            return;
        }
        let busy = long && self.flavor == Flavor::Marlin && !self.faults.busy_interval.is_zero();
        self.current = Some(Running {
            heating,
            next_busy: busy.then(|| now + self.faults.busy_interval),
            done_at: now + time,
            cmd,
        });
    }

    /// A command finished: its effects, its reply, the record, its `ok`, then the
    /// faults that count job commands.
    pub(super) fn complete(&mut self, cmd: String, now: Instant) {
        let word = command_word(&cmd).unwrap_or_default();
        let (known, ok) = self.execute(&word, &cmd, now);
        let job = known && !is_housekeeping(&cmd);
        {
            let mut record = lock(&self.shared);
            record.executed.push(Executed { text: cmd, job });
            record.position = self.pos;
        }
        self.send_ok(&ok);
        if job {
            self.job_done += 1;
            self.after_job_command();
        }
    }

    fn after_job_command(&mut self) {
        let n = self.job_done;
        if let Some((at, message)) = &self.faults.fatal_after
            && *at == n
        {
            let message = message.clone();
            self.log(format!("fatal error after job command {n}"));
            self.fatal(&message);
        } else if self.faults.reset_after == Some(n) {
            self.log(format!("reset after job command {n}"));
            self.reboot(Instant::now());
        } else if self.faults.disconnect_after == Some(n) {
            self.log(format!("disconnect after job command {n}"));
            // Closing the master hangs up the slave and flushes what the host has not
            // read yet: linger (doing nothing) so that the last `ok` gets through.
            self.mode = Mode::Halted;
            self.close_at = Some(Instant::now() + LINGER);
        }
    }

    /// Runs one command's effects and replies (all but the `ok`). Returns whether the
    /// command was known and the `ok` line to send.
    fn execute(&mut self, word: &str, cmd: &str, now: Instant) -> (bool, String) {
        let ok = "ok".to_string();
        if !self.knows(word) {
            let reply = match self.flavor {
                Flavor::Marlin => format!("echo:Unknown command: \"{cmd}\""),
                Flavor::Klipper => {
                    let first = cmd.split_whitespace().next().unwrap_or("");
                    format!("// Unknown command:\"{}\"", first.to_uppercase())
                }
                Flavor::Rrf => format!("Error: Unsupported command: {cmd}"),
            };
            self.send(&reply);
            return (false, ok);
        }
        let params = params(cmd);
        let get = |letter: u8| -> Option<&str> {
            params.iter().find(|(l, _)| *l == letter).map(|(_, v)| *v)
        };
        match word {
            "G0" | "G1" | "G2" | "G3" => {
                let mut target = self.pos;
                for (axis, letter) in [b'X', b'Y', b'Z', b'E'].into_iter().enumerate() {
                    let Some(value) = get(letter) else { continue };
                    let value = match self.flavor {
                        Flavor::Klipper => match value.parse::<f64>() {
                            Ok(v) => v,
                            Err(_) => {
                                self.send(&format!("!! Unable to parse move '{cmd}'"));
                                return (false, ok);
                            }
                        },
                        Flavor::Marlin | Flavor::Rrf => lenient_f64(value),
                    };
                    let relative = if axis == 3 {
                        self.e_relative()
                    } else {
                        self.relative
                    };
                    target[axis] = if relative {
                        target[axis] + value
                    } else {
                        value
                    };
                }
                self.pos = target;
            }
            "G28" => {
                let named: Vec<usize> = (0..3).filter(|&a| get(b"XYZ"[a]).is_some()).collect();
                for axis in if named.is_empty() {
                    vec![0, 1, 2]
                } else {
                    named
                } {
                    self.pos[axis] = 0.0;
                }
            }
            "G90" | "G91" => {
                self.relative = word == "G91";
                if self.flavor != Flavor::Klipper {
                    self.relative_e = self.relative;
                }
            }
            "G92" => {
                let mut any = false;
                for (axis, letter) in [b'X', b'Y', b'Z', b'E'].into_iter().enumerate() {
                    if let Some(value) = get(letter) {
                        self.pos[axis] = lenient_f64(value);
                        any = true;
                    }
                }
                if !any && self.flavor == Flavor::Klipper {
                    self.pos = [0.0; 4];
                }
            }
            "M82" | "M83" => self.relative_e = word == "M83",
            "M104" | "M109" | "M140" | "M190" => self.set_target(word, cmd),
            "M105" => return (true, format!("ok {}", self.temp_line())),
            "M110" => {
                if self.flavor != Flavor::Klipper
                    && let Some(n) = get(b'N')
                {
                    self.last_n = strtol(n.as_bytes());
                }
            }
            "M114" => {
                let [x, y, z, e] = self.pos;
                let line = match self.flavor {
                    Flavor::Marlin => {
                        format!("X:{x:.2} Y:{y:.2} Z:{z:.2} E:{e:.2} Count X:0 Y:0 Z:0")
                    }
                    Flavor::Klipper => format!("X:{x:.3} Y:{y:.3} Z:{z:.3} E:{e:.3}"),
                    Flavor::Rrf => format!(
                        "X:{x:.3} Y:{y:.3} Z:{z:.3} E:{e:.3} Count 0 0 0 \
                         Machine {x:.3} {y:.3} {z:.3} Bed comp 0.000"
                    ),
                };
                self.send(&line);
            }
            "M115" => match self.flavor {
                Flavor::Marlin => {
                    self.send(MARLIN_FIRMWARE);
                    let caps: Vec<String> = self
                        .capabilities
                        .iter()
                        .map(|(name, on)| format!("Cap:{name}:{}", u8::from(*on)))
                        .collect();
                    for cap in caps {
                        self.send(&cap);
                    }
                }
                Flavor::Klipper => {
                    return (
                        true,
                        "ok FIRMWARE_NAME:Klipper FIRMWARE_VERSION:v0.12.0-sim".into(),
                    );
                }
                Flavor::Rrf => self.send(RRF_FIRMWARE),
            },
            "M118" => {
                let mut rest = cmd[cmd.find("M118").map_or(0, |at| at + 4)..].trim_start();
                let mut prefix = String::new();
                while let Some((flag, tail)) = rest.split_once(' ')
                    && matches!(flag, "A1" | "E1" | "P0" | "P1" | "P2")
                {
                    match flag {
                        "A1" => prefix.insert_str(0, "//"),
                        "E1" => prefix.push_str("echo:"),
                        _ => {}
                    }
                    rest = tail.trim_start();
                }
                self.send(&format!("{prefix}{rest}"));
            }
            "M155" => {
                let seconds = get(b'S').map_or(0.0, lenient_f64);
                if seconds > 0.0 {
                    let every = Duration::from_secs_f64(seconds);
                    self.autoreport = Some(every);
                    self.next_report = Some(now + every);
                } else {
                    self.autoreport = None;
                    self.next_report = None;
                }
            }
            _ => {}
        }
        (true, ok)
    }

    /// M104/M109 set the hotend's target, M140/M190 the bed's (`S`, or M109's `R`). The
    /// simulated heaters are always at their target.
    fn set_target(&mut self, word: &str, cmd: &str) {
        let params = params(cmd);
        let Some((_, value)) = params.iter().find(|(l, _)| *l == b'S' || *l == b'R') else {
            return;
        };
        let value = lenient_f64(value);
        match word {
            "M104" | "M109" => self.hotend = value,
            _ => self.bed = value,
        }
    }

    fn knows(&self, word: &str) -> bool {
        const COMMON: &[&str] = &[
            "G0", "G1", "G2", "G3", "G4", "G28", "G90", "G91", "G92", "M17", "M18", "M73", "M82",
            "M83", "M84", "M104", "M105", "M106", "M107", "M109", "M110", "M112", "M114", "M115",
            "M117", "M118", "M140", "M190", "M204", "M220", "M221", "M400", "T0",
        ];
        const MARLIN_RRF: &[&str] = &[
            "G10", "G11", "G20", "G21", "G29", "M108", "M201", "M203", "M205", "M300", "M410",
            "M500", "M501", "M502", "M503", "M900", "M999",
        ];
        COMMON.contains(&word)
            || (self.flavor != Flavor::Klipper && MARLIN_RRF.contains(&word))
            || (word == "M155" && self.flavor == Flavor::Marlin && self.cap("AUTOREPORT_TEMP"))
    }

    fn e_relative(&self) -> bool {
        match self.flavor {
            Flavor::Klipper => self.relative || self.relative_e,
            Flavor::Marlin | Flavor::Rrf => self.relative_e,
        }
    }

    pub(super) fn cap(&self, name: &str) -> bool {
        self.capabilities.iter().any(|(n, on)| n == name && *on)
    }

    /// M112: Marlin prints the kill message and halts, RRF halts, Klipper shuts down.
    pub(super) fn kill(&mut self, cmd: &str) {
        lock(&self.shared).executed.push(Executed {
            text: cmd.to_string(),
            job: true,
        });
        self.current = None;
        match self.flavor {
            Flavor::Marlin => {
                self.send(KILLED);
                self.mode = Mode::Halted;
            }
            Flavor::Rrf => self.mode = Mode::Halted,
            Flavor::Klipper => {
                let reason = "Shutdown due to M112 command".to_string();
                self.send("// Klipper state: Shutdown");
                self.send(&format!("!! {reason}"));
                self.mode = Mode::Shutdown(reason);
            }
        }
        self.log("killed by M112".into());
    }

    fn fatal(&mut self, message: &str) {
        for line in message.lines() {
            self.send(line);
        }
        self.current = None;
        match self.flavor {
            Flavor::Marlin => {
                if !message.contains("kill() called") {
                    self.send(KILLED);
                }
                self.mode = Mode::Halted;
            }
            Flavor::Rrf => self.mode = Mode::Halted,
            Flavor::Klipper => {
                let first = message.lines().next().unwrap_or("Shutdown");
                let reason = first.trim_start_matches("!! ").trim_start_matches("Error:");
                self.mode = Mode::Shutdown(reason.trim().to_string());
            }
        }
    }

    /// A board reset: everything volatile is forgotten; Marlin prints its banner.
    pub(super) fn reboot(&mut self, now: Instant) {
        self.rx.clear();
        self.isr.clear();
        self.current = None;
        self.mode = Mode::Running;
        self.last_n = 0;
        self.pos = [0.0; 4];
        self.relative = false;
        self.relative_e = false;
        self.hotend = DEFAULT_HOTEND;
        self.bed = DEFAULT_BED;
        self.autoreport = self.faults.temp_reports;
        self.next_report = self.autoreport.map(|every| now + every);
        lock(&self.shared).position = self.pos;
        if self.flavor == Flavor::Marlin {
            self.write_line(&[0x00, 0x80, 0xFE, 0xFF]);
            for line in MARLIN_BANNER {
                self.send(line);
            }
        }
    }
}
