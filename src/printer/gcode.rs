//! G-code lines as the host sends them, and the firmware's replies as the host reads
//! them. Pure functions, no state.

/// Longest numbered line sent (bytes, without the newline): Marlin truncates commands
/// beyond its 96-byte buffer silently, so longer lines are refused up front.
pub const MAX_LINE: usize = 90;

/// A job line reduced to what the firmware needs: comments (`; …` and `( … )`) and
/// surrounding whitespace removed; `None` if nothing is left.
pub fn clean(line: &str) -> Option<&str> {
    let line = match line.find(';') {
        Some(i) => &line[..i],
        None => line,
    };
    // Parenthesised comments are rare and only ever at the end in slicer output; a
    // line that starts with one is a comment line.
    let line = match line.find('(') {
        Some(i) => &line[..i],
        None => line,
    };
    let line = line.trim();
    (!line.is_empty()).then_some(line)
}

/// XOR of every byte: Marlin's line checksum.
pub fn checksum(text: &str) -> u8 {
    text.bytes().fold(0, |a, b| a ^ b)
}

/// `N<n> <command>*<checksum>` followed by a newline.
pub fn numbered(n: u64, command: &str) -> String {
    let body = format!("N{n} {command}");
    format!("{body}*{}\n", checksum(&body))
}

/// The command word of a line (`G28`, `M109`, `T0`), upper-cased.
pub fn command_word(command: &str) -> String {
    command
        .split_whitespace()
        .next()
        .unwrap_or("")
        .to_ascii_uppercase()
}

/// Commands whose `ok` comes only when they finish, seconds to minutes later: no
/// ok-timeout applies while one is in flight (busy lines and temperatures show life).
pub fn is_long_running(command: &str) -> bool {
    matches!(
        command_word(command).as_str(),
        "G4" | "G28"
            | "G29"
            | "G30"
            | "G32"
            | "M109"
            | "M190"
            | "M191"
            | "M116"
            | "M400"
            | "M600"
            | "M226"
            | "M303"
    )
}

/// Temperatures reported on one line.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Temperatures {
    /// Hot end (first tool): (current, target) °C.
    pub tool: Option<(f64, f64)>,
    /// Bed: (current, target) °C.
    pub bed: Option<(f64, f64)>,
}

/// Parses `T:210.0 /215.0 B:60.0 /60.0 @:127 …` (also `T0:`, `T:210/215`, missing
/// targets) anywhere on a line; `None` if it reports no temperature.
pub fn temperatures(line: &str) -> Option<Temperatures> {
    let mut t = Temperatures::default();
    let words: Vec<&str> = line.split_whitespace().collect();
    let mut i = 0;
    while i < words.len() {
        let w = words[i];
        let (key, rest) = match w.split_once(':') {
            Some(kv) => kv,
            None => {
                i += 1;
                continue;
            }
        };
        let slot = match key {
            "T" | "T0" => &mut t.tool,
            "B" => &mut t.bed,
            _ => {
                i += 1;
                continue;
            }
        };
        // `T:210.0 /215.0`, `T:210.0/215.0` or `T:210.0`.
        let (current, mut target) = match rest.split_once('/') {
            Some((c, tg)) => (c.parse::<f64>().ok(), tg.parse::<f64>().ok()),
            None => (rest.parse::<f64>().ok(), None),
        };
        if target.is_none()
            && let Some(next) = words.get(i + 1).and_then(|n| n.strip_prefix('/'))
        {
            target = next.parse().ok();
            i += 1;
        }
        // The first report of a sensor wins (`T:` and then `T0:` on one line).
        if slot.is_none()
            && let Some(c) = current
        {
            *slot = Some((c, target.unwrap_or(0.0)));
        }
        i += 1;
    }
    (t.tool.is_some() || t.bed.is_some()).then_some(t)
}

/// The line number a resend request asks for: `Resend: 5`, `Resend:5`, `rs N5`, `rs 5`.
pub fn resend_request(line: &str) -> Option<u64> {
    let lower = line.trim().to_ascii_lowercase();
    let rest = lower
        .strip_prefix("resend")
        .or_else(|| lower.strip_prefix("rs"))?;
    let rest = rest
        .trim_start_matches([':', ' '])
        .trim_start_matches(['n', ':']);
    let digits: String = rest.chars().take_while(char::is_ascii_digit).collect();
    digits.parse().ok()
}

/// What one line from the firmware means to the host.
#[derive(Clone, Debug, PartialEq)]
pub enum Reply {
    /// `ok`, possibly with temperatures or `N… P… B…` on the same line.
    Ok(Option<Temperatures>),
    /// A resend request for this line number.
    Resend(u64),
    /// The board (re)started.
    Start,
    /// `busy:`: alive, working on a long command.
    Busy,
    /// `wait`: idle with an empty queue.
    Wait,
    /// A temperature report without `ok`.
    Temperatures(Temperatures),
    /// A host action request (`//action:pause`).
    Action(String),
    /// An error the firmware recovers from by asking for a resend.
    LineError(String),
    /// "No Line Number with checksum": the firmware sends no resend; counts as ok.
    MissingLineNumber(String),
    /// An unknown command: logged, nothing else.
    UnknownCommand(String),
    /// The firmware stopped (killed, thermal runaway, MINTEMP/MAXTEMP, …).
    Fatal(String),
    /// Any other error: logged.
    OtherError(String),
    /// `FIRMWARE_NAME:…` (M115).
    FirmwareInfo(String),
    /// `Cap:NAME:1`.
    Capability(String, bool),
    /// Anything else (`echo:`, `//`, banners): logged.
    Info(String),
}

/// Classifies one line the firmware sent (already decoded and trimmed).
pub fn parse_reply(line: &str) -> Reply {
    let lower = line.to_ascii_lowercase();
    if lower == "ok" || lower.starts_with("ok ") || lower.starts_with("ok:") {
        return Reply::Ok(temperatures(line));
    }
    if resend_request(line).is_some()
        && (lower.starts_with("resend") || lower.starts_with("rs ") || lower.starts_with("rs:"))
    {
        return Reply::Resend(resend_request(line).unwrap_or(0));
    }
    if lower == "start" {
        return Reply::Start;
    }
    if lower.starts_with("busy:") || lower.starts_with("echo:busy") {
        return Reply::Busy;
    }
    if lower == "wait" {
        return Reply::Wait;
    }
    if let Some(action) = lower.strip_prefix("//action:") {
        return Reply::Action(action.trim().to_owned());
    }
    if let Some(cap) = line.strip_prefix("Cap:") {
        let (name, value) = cap.rsplit_once(':').unwrap_or((cap, "0"));
        return Reply::Capability(name.to_owned(), value.trim() == "1");
    }
    if line.starts_with("FIRMWARE_NAME:") {
        return Reply::FirmwareInfo(line.to_owned());
    }
    let fatal_words = [
        "kill() called",
        "printer halted",
        "thermal runaway",
        "mintemp",
        "maxtemp",
        "printer stopped",
        "heating failed",
    ];
    let is_error =
        lower.starts_with("error") || lower.starts_with("!!") || lower.starts_with("fatal:");
    if is_error {
        if lower.starts_with("fatal:") || fatal_words.iter().any(|w| lower.contains(w)) {
            return Reply::Fatal(line.to_owned());
        }
        if lower.contains("no line number with checksum") || lower.contains("missing linenumber") {
            return Reply::MissingLineNumber(line.to_owned());
        }
        let line_errors = [
            "checksum",
            "line number",
            "expected line",
            "format error",
            "wrong checksum",
        ];
        if line_errors.iter().any(|w| lower.contains(w)) {
            return Reply::LineError(line.to_owned());
        }
        if lower.contains("unknown command") {
            return Reply::UnknownCommand(line.to_owned());
        }
        // Klipper reports every failed command as `!! …`; while a job runs it means the
        // command was not carried out, which the job cannot survive.
        if lower.starts_with("!!") {
            return Reply::Fatal(line.to_owned());
        }
        return Reply::OtherError(line.to_owned());
    }
    if lower.contains("unknown command") {
        return Reply::UnknownCommand(line.to_owned());
    }
    if let Some(t) = temperatures(line) {
        return Reply::Temperatures(t);
    }
    Reply::Info(line.to_owned())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn comments_and_blank_lines_go_text_stays() {
        assert_eq!(clean("G1 X10 Y5 ; move"), Some("G1 X10 Y5"));
        assert_eq!(clean("; layer 2"), None);
        assert_eq!(clean("   "), None);
        assert_eq!(clean("(comment) G1"), None);
        assert_eq!(clean("M117 Hello"), Some("M117 Hello"));
    }

    #[test]
    fn the_hello_has_marlins_checksum() {
        assert_eq!(numbered(0, "M110 N0"), "N0 M110 N0*125\n");
        assert_eq!(checksum("N1 G28"), b'N' ^ b'1' ^ b' ' ^ b'G' ^ b'2' ^ b'8');
    }

    #[test]
    fn resend_requests_in_every_spelling() {
        for (line, n) in [
            ("Resend: 5", 5),
            ("Resend:5", 5),
            ("rs N7", 7),
            ("rs 12", 12),
            ("RESEND: 3", 3),
        ] {
            assert_eq!(resend_request(line), Some(n), "{line}");
            assert_eq!(parse_reply(line), Reply::Resend(n), "{line}");
        }
        assert_eq!(resend_request("ok"), None);
    }

    #[test]
    fn temperatures_in_the_usual_shapes() {
        let t = temperatures("ok T:210.0 /215.0 B:60.0 /60.0 @:127 B@:0").unwrap();
        assert_eq!(t.tool, Some((210.0, 215.0)));
        assert_eq!(t.bed, Some((60.0, 60.0)));
        let t = temperatures("T:23.0/220.0 T0:23.0/220.0 T1:50.2/210.0 B:60.0").unwrap();
        assert_eq!(t.tool, Some((23.0, 220.0)));
        assert_eq!(t.bed, Some((60.0, 0.0)));
        let t = temperatures("ok B:60.0 /60.0 T0:210.0 /210.0").unwrap();
        assert_eq!(t.tool, Some((210.0, 210.0)));
        assert_eq!(temperatures("echo:busy: processing"), None);
        assert_eq!(temperatures("X:1.00 Y:2.00 Z:3.00 E:0.00 Count X:0"), None);
    }

    #[test]
    fn replies_are_classified_as_octoprint_does() {
        assert_eq!(parse_reply("ok"), Reply::Ok(None));
        assert!(matches!(
            parse_reply("ok T:20 /0 B:20 /0"),
            Reply::Ok(Some(_))
        ));
        assert!(matches!(parse_reply("ok N12 P15 B3"), Reply::Ok(None)));
        assert_eq!(parse_reply("start"), Reply::Start);
        assert_eq!(parse_reply("echo:busy: processing"), Reply::Busy);
        assert_eq!(parse_reply("busy: paused for user"), Reply::Busy);
        assert_eq!(parse_reply("wait"), Reply::Wait);
        assert_eq!(parse_reply("//action:pause"), Reply::Action("pause".into()));
        assert_eq!(
            parse_reply("Cap:AUTOREPORT_TEMP:1"),
            Reply::Capability("AUTOREPORT_TEMP".into(), true)
        );
        assert_eq!(
            parse_reply("Cap:EMERGENCY_PARSER:0"),
            Reply::Capability("EMERGENCY_PARSER".into(), false)
        );
        for line in [
            "Error:checksum mismatch, Last Line: 4",
            "Error:Line Number is not Last Line Number+1, Last Line: 4",
            "Error:expected line 3 got 4",
            "Error:No Checksum with line number, Last Line: 4",
        ] {
            assert!(matches!(parse_reply(line), Reply::LineError(_)), "{line}");
        }
        assert!(matches!(
            parse_reply("Error:No Line Number with checksum, Last Line: 4"),
            Reply::MissingLineNumber(_)
        ));
        assert!(matches!(
            parse_reply("echo:Unknown command: \"G999\""),
            Reply::UnknownCommand(_)
        ));
        for line in [
            "Error:Printer halted. kill() called!",
            "Error:Thermal Runaway, system stopped! Heater_ID: bed",
            "Error:MINTEMP triggered, system stopped! Heater_ID: E0",
            "Error:MAXTEMP triggered",
            "Error:Printer stopped due to errors. Fix the error and use M999 to restart.",
            "fatal: something",
            "!! Move out of range: 300.000 0.000 0.000 [0.000]",
        ] {
            assert!(matches!(parse_reply(line), Reply::Fatal(_)), "{line}");
        }
        assert!(matches!(
            parse_reply("T:210.0 /210.0 B:60.0 /60.0 @:0"),
            Reply::Temperatures(_)
        ));
        assert!(matches!(parse_reply("echo:SD card ok"), Reply::Info(_)));
        assert!(matches!(
            parse_reply("FIRMWARE_NAME:Marlin 2.1.2 PROTOCOL_VERSION:1.0"),
            Reply::FirmwareInfo(_)
        ));
    }

    #[test]
    fn long_commands_are_known() {
        for c in [
            "G28",
            "g28 X",
            "M109 S210",
            "M190 S60",
            "M400",
            "G4 P500",
            "G29",
        ] {
            assert!(is_long_running(c), "{c}");
        }
        for c in ["G1 X1", "M104 S200", "M105"] {
            assert!(!is_long_running(c), "{c}");
        }
    }
}
