//! Loads a local HTML page in real headless chromium and reports what a reader would see broken.
//!
//! Speaks the Chrome DevTools Protocol over `--remote-debugging-pipe`: chromium reads
//! NUL-terminated JSON on fd 3 and writes it on fd 4. Two FIFOs and `sh` give the child those
//! fds, so no unsafe code and no extra crates are needed, and no TCP port can clash between
//! tests running in parallel.

use std::collections::{HashMap, VecDeque};
use std::fmt::Write as _;
use std::fs::{File, OpenOptions};
use std::io::{BufRead, BufReader, Write};
use std::os::unix::ffi::OsStrExt;
use std::os::unix::fs::PermissionsExt;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc::{self, Receiver, RecvTimeoutError};
use std::sync::{Arc, Mutex};
use std::thread;
use std::time::{Duration, Instant};

use serde_json::{Value, json};

/// Everything one `check_page` has to finish in; a hung browser must not hang the test run.
const TIMEOUT: Duration = Duration::from_secs(60);
/// Time after the load event for late errors (promise rejections, first timers) to arrive.
const SETTLE: Duration = Duration::from_millis(300);
/// How long a polite `Browser.close` gets before the browser is killed.
const CLOSE_GRACE: Duration = Duration::from_secs(5);
/// CSS width of the page; a fixed width keeps screenshots comparable between machines.
const PAGE_WIDTH: u32 = 1000;
/// Chromium's largest texture side; a page taller than this is cut off in the screenshot.
const MAX_SHOT_HEIGHT: f64 = 16384.0;
/// Lines of chromium's stderr kept to explain a failed start.
const STDERR_TAIL: usize = 12;

/// Lists the `src` of every image that did not decode. Runs after the load event, when
/// every eager image has either finished or failed.
const BROKEN_IMAGES_JS: &str = "Array.from(document.images)\
    .filter(i => !(i.complete && i.naturalWidth > 0))\
    .map(i => i.currentSrc || i.src || i.outerHTML)";

/// What a page looked like in the browser.
pub struct PageCheck {
    /// `console.error` calls, uncaught exceptions and browser log entries of level error.
    pub console_errors: Vec<String>,
    /// Resource loads that failed, as `URL: error`.
    pub failed_loads: Vec<String>,
    /// `src` of each `<img>` that was not complete with a natural width after the load event.
    pub broken_images: Vec<String>,
    /// Full-page PNG screenshot, one pixel per CSS pixel, `PAGE_WIDTH` wide unless the page
    /// overflows sideways.
    pub screenshot_png: Vec<u8>,
    /// What the probe expression (see [`check_url`]) evaluated to; null without one.
    pub probe: Value,
}

impl PageCheck {
    /// True when nothing went wrong; the screenshot is not judged.
    pub fn is_clean(&self) -> bool {
        self.console_errors.is_empty()
            && self.failed_loads.is_empty()
            && self.broken_images.is_empty()
    }
}

// By hand, so that a failed assertion prints the findings and not a wall of PNG bytes.
impl std::fmt::Debug for PageCheck {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PageCheck")
            .field("console_errors", &self.console_errors)
            .field("failed_loads", &self.failed_loads)
            .field("broken_images", &self.broken_images)
            .field(
                "screenshot_png",
                &format_args!("{} bytes", self.screenshot_png.len()),
            )
            .finish()
    }
}

/// The chromium executable, or None (then the caller skips). If env CLEAVE_REQUIRE_BROWSER is
/// set and none is found, panic with a clear message (CI sets it).
///
/// `CLEAVE_CHROMIUM` names the executable explicitly; otherwise the usual names are looked up
/// on `PATH`.
pub fn chromium() -> Option<PathBuf> {
    let found = std::env::var_os("CLEAVE_CHROMIUM")
        .map(PathBuf::from)
        .filter(|p| is_executable(p))
        .or_else(|| {
            let path = std::env::var_os("PATH")?;
            let names = [
                "chromium",
                "chromium-browser",
                "google-chrome",
                "google-chrome-stable",
                "chrome",
                "headless_shell",
            ];
            std::env::split_paths(&path)
                .flat_map(|dir| names.map(|n| dir.join(n)))
                .find(|p| is_executable(p))
        });
    if found.is_none() {
        // CI must really run the browser checks: there a missing browser is a failure, not a skip.
        assert!(
            std::env::var_os("CLEAVE_REQUIRE_BROWSER").is_none(),
            "CLEAVE_REQUIRE_BROWSER is set but no chromium was found \
             (set CLEAVE_CHROMIUM or put chromium on PATH)"
        );
        eprintln!("SKIPPED: no chromium found (set CLEAVE_CHROMIUM or put chromium on PATH)");
    }
    found
}

fn is_executable(path: &Path) -> bool {
    path.metadata()
        .is_ok_and(|m| m.is_file() && m.permissions().mode() & 0o111 != 0)
}

/// Loads `html` (a local file) and checks it. Err(String) with a clear reason on any failure
/// (browser did not start, protocol error, timeout after ~60 s — then kill the browser).
pub fn check_page(browser: &Path, html: &Path) -> Result<PageCheck, String> {
    check_page_within(browser, html, TIMEOUT)
}

/// `check_page` with its own time limit, so the timeout itself can be tested quickly.
fn check_page_within(browser: &Path, html: &Path, timeout: Duration) -> Result<PageCheck, String> {
    check_page_watched(browser, html, timeout, &mut None)
}

/// Loads `url` (a served page) and checks it like [`check_page`]; before the
/// screenshot, `probe` (a JavaScript expression, awaited if it is a promise) runs in
/// the page and its value lands in [`PageCheck::probe`]. A probe that waits for the
/// page's own rendering makes the screenshot show it.
pub fn check_url(browser: &Path, url: &str, probe: &str) -> Result<PageCheck, String> {
    check_loaded(browser, url, Some(probe), TIMEOUT, &mut None)
}

/// `check_page_within` that also tells the browser's process group (set once it
/// started), so a test can check that nothing of it is left.
fn check_page_watched(
    browser: &Path,
    html: &Path,
    timeout: Duration,
    group: &mut Option<u32>,
) -> Result<PageCheck, String> {
    let html = html
        .canonicalize()
        .map_err(|e| format!("cannot open {}: {e}", html.display()))?;
    if !html.is_file() {
        return Err(format!("{} is not a file", html.display()));
    }
    check_loaded(browser, &file_url(&html), None, timeout, group)
}

/// Loads `url` in a fresh browser and collects what went wrong on the page.
fn check_loaded(
    browser: &Path,
    url: &str,
    probe: Option<&str>,
    timeout: Duration,
    group: &mut Option<u32>,
) -> Result<PageCheck, String> {
    let mut cdp = Cdp::launch(browser, timeout)?;
    *group = Some(cdp.child.id());

    // A fresh target rather than the startup tab: its id is known and nothing ran in it yet.
    let target = cdp.call(None, "Target.createTarget", json!({ "url": "about:blank" }))?;
    let target_id = str_field(&target, "targetId")?;
    let attached = cdp.call(
        None,
        "Target.attachToTarget",
        json!({ "targetId": target_id, "flatten": true }),
    )?;
    let session = str_field(&attached, "sessionId")?;
    cdp.session = Some(session.clone());
    let s = Some(session.as_str());

    // Enabled before navigating so errors during parsing are not missed.
    for domain in ["Runtime", "Log", "Network", "Page"] {
        cdp.call(s, &format!("{domain}.enable"), json!({}))?;
    }
    cdp.call(
        s,
        "Emulation.setDeviceMetricsOverride",
        json!({ "width": PAGE_WIDTH, "height": 800, "deviceScaleFactor": 1, "mobile": false }),
    )?;
    let nav = cdp.call(s, "Page.navigate", json!({ "url": url }))?;
    if let Some(err) = nav.get("errorText").and_then(Value::as_str) {
        return Err(format!("loading {url} failed: {err}"));
    }
    cdp.wait_for_load()?;
    cdp.settle()?;
    let probe = match probe {
        None => Value::Null,
        Some(expression) => {
            let eval = cdp.call(
                s,
                "Runtime.evaluate",
                json!({ "expression": expression, "returnByValue": true, "awaitPromise": true }),
            )?;
            if let Some(details) = eval.get("exceptionDetails") {
                return Err(format!("the probe failed: {details}"));
            }
            // Whatever the probe's own requests left to report.
            cdp.settle()?;
            eval["result"]["value"].clone()
        }
    };

    let eval = cdp.call(
        s,
        "Runtime.evaluate",
        json!({ "expression": BROKEN_IMAGES_JS, "returnByValue": true }),
    )?;
    if let Some(details) = eval.get("exceptionDetails") {
        return Err(format!("listing images failed: {details}"));
    }
    let broken_images = eval["result"]["value"]
        .as_array()
        .ok_or_else(|| format!("listing images returned {eval}"))?
        .iter()
        .map(|v| v.as_str().map_or_else(|| v.to_string(), str::to_owned))
        .collect();

    // An explicit clip, as Puppeteer does for full-page shots: the size does not then depend on
    // how this chromium version reads captureBeyondViewport, and very tall pages are capped.
    let metrics = cdp.call(s, "Page.getLayoutMetrics", json!({}))?;
    let size = &metrics["cssContentSize"];
    let (Some(width), Some(height)) = (size["width"].as_f64(), size["height"].as_f64()) else {
        return Err(format!("no content size in {metrics}"));
    };
    let shot = cdp.call(
        s,
        "Page.captureScreenshot",
        json!({
            "format": "png",
            "captureBeyondViewport": true,
            "clip": {
                "x": 0, "y": 0, "scale": 1,
                "width": width.max(1.0),
                "height": height.clamp(1.0, MAX_SHOT_HEIGHT),
            },
        }),
    )?;
    let screenshot_png = base64_decode(&str_field(&shot, "data")?)?;

    cdp.close();
    Ok(PageCheck {
        console_errors: std::mem::take(&mut cdp.console_errors),
        failed_loads: std::mem::take(&mut cdp.failed_loads),
        broken_images,
        screenshot_png,
        probe,
    })
}

fn str_field(v: &Value, key: &str) -> Result<String, String> {
    v[key]
        .as_str()
        .map(str::to_owned)
        .ok_or_else(|| format!("no {key} in {v}"))
}

/// A running chromium and what its page reported so far.
struct Cdp {
    child: Child,
    /// Messages to fd 3.
    to_browser: File,
    /// Messages from fd 4, parsed by the reader thread so receiving can time out.
    from_browser: Receiver<Result<Value, String>>,
    from_path: PathBuf,
    stderr_tail: Arc<Mutex<VecDeque<String>>>,
    next_id: u64,
    timeout: Duration,
    deadline: Instant,
    /// The page's flat session; events from anything else are ignored.
    session: Option<String>,
    exited: bool,
    loaded: bool,
    crashed: bool,
    console_errors: Vec<String>,
    failed_loads: Vec<String>,
    request_urls: HashMap<String, String>,
    /// Holds the FIFOs and the profile; dropped after the browser is gone.
    _dir: tempfile::TempDir,
}

impl Cdp {
    fn launch(browser: &Path, timeout: Duration) -> Result<Self, String> {
        let deadline = Instant::now() + timeout;
        let dir = tempfile::Builder::new()
            .prefix("cleave-chromium-")
            .tempdir()
            .map_err(|e| format!("cannot make a temporary folder: {e}"))?;
        let to_path = dir.path().join("to-browser");
        let from_path = dir.path().join("from-browser");
        for fifo in [&to_path, &from_path] {
            let status = Command::new("mkfifo")
                .arg(fifo)
                .status()
                .map_err(|e| format!("cannot run mkfifo: {e}"))?;
            if !status.success() {
                return Err(format!("mkfifo {} failed: {status}", fifo.display()));
            }
        }

        // Read+write never blocks on a Linux FIFO, so this cannot hang if chromium never starts,
        // and the shell's read-open then finds a writer and does not block either.
        let to_browser = OpenOptions::new()
            .read(true)
            .write(true)
            .open(&to_path)
            .map_err(|e| format!("cannot open {}: {e}", to_path.display()))?;

        let (tx, from_browser) = mpsc::channel();
        let reader_path = from_path.clone();
        thread::spawn(move || read_messages(&reader_path, &tx));

        let profile = dir.path().join("profile");
        let spawned = Command::new("sh")
            .arg("-c")
            .arg(r#"exec "$0" "$@" 3<"$CLEAVE_CDP_IN" 4>"$CLEAVE_CDP_OUT""#)
            .arg(browser)
            .args([
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--remote-debugging-pipe",
                "--no-first-run",
                "--no-default-browser-check",
                "--disable-extensions",
                "--disable-background-networking",
                "--disable-component-update",
                "--disable-sync",
                "--disable-dev-shm-usage",
                "--hide-scrollbars",
                "--mute-audio",
            ])
            .arg(format!("--user-data-dir={}", profile.display()))
            .env("CLEAVE_CDP_IN", &to_path)
            .env("CLEAVE_CDP_OUT", &from_path)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            // Own process group, so a timeout can kill the renderers and helpers too.
            .process_group(0)
            .spawn();
        let mut child = match spawned {
            Ok(child) => child,
            Err(e) => {
                wake_reader(&from_path);
                return Err(format!("cannot start sh for {}: {e}", browser.display()));
            }
        };

        // Chromium is noisy on stderr (dbus, GPU); it is kept only to explain a failed start,
        // and must be drained or chromium blocks once the pipe fills.
        let stderr_tail = Arc::new(Mutex::new(VecDeque::new()));
        if let Some(stderr) = child.stderr.take() {
            let tail = Arc::clone(&stderr_tail);
            thread::spawn(move || drain_stderr(stderr, &tail));
        }

        Ok(Self {
            child,
            to_browser,
            from_browser,
            from_path,
            stderr_tail,
            next_id: 0,
            timeout,
            deadline,
            session: None,
            exited: false,
            loaded: false,
            crashed: false,
            console_errors: Vec::new(),
            failed_loads: Vec::new(),
            request_urls: HashMap::new(),
            _dir: dir,
        })
    }

    /// Sends a command and waits for its answer, noting the events that arrive meanwhile.
    fn call(
        &mut self,
        session: Option<&str>,
        method: &str,
        params: Value,
    ) -> Result<Value, String> {
        self.next_id += 1;
        let id = self.next_id;
        let mut msg = json!({ "id": id, "method": method, "params": params });
        if let Some(s) = session {
            msg["sessionId"] = json!(s);
        }
        let mut bytes = serde_json::to_vec(&msg).map_err(|e| format!("encoding {method}: {e}"))?;
        bytes.push(0);
        self.to_browser
            .write_all(&bytes)
            .map_err(|e| format!("sending {method} to chromium: {e}"))?;
        loop {
            let mut msg = self.recv(method)?;
            if msg["id"].as_u64() == Some(id) {
                if let Some(err) = msg.get("error") {
                    return Err(format!("{method} failed: {err}"));
                }
                return Ok(msg["result"].take());
            }
            self.observe(&msg)?;
        }
    }

    fn wait_for_load(&mut self) -> Result<(), String> {
        while !self.loaded {
            let msg = self.recv("the load event")?;
            self.observe(&msg)?;
        }
        Ok(())
    }

    fn settle(&mut self) -> Result<(), String> {
        let until = (Instant::now() + SETTLE).min(self.deadline);
        while let Some(msg) = self.recv_until("late events", until)? {
            self.observe(&msg)?;
        }
        Ok(())
    }

    /// The next message; running past the deadline is an error.
    fn recv(&mut self, waiting_for: &str) -> Result<Value, String> {
        self.recv_until(waiting_for, self.deadline)?.ok_or_else(|| {
            format!(
                "timed out after {} s waiting for {waiting_for}; chromium was killed",
                self.timeout.as_secs()
            )
        })
    }

    /// The next message, or None if none came by `until`.
    fn recv_until(&mut self, waiting_for: &str, until: Instant) -> Result<Option<Value>, String> {
        let now = Instant::now();
        // Checked first: a page flooding events would otherwise keep a zero timeout fed forever.
        if now >= until {
            return Ok(None);
        }
        let left = until - now;
        match self.from_browser.recv_timeout(left) {
            Ok(msg) => msg.map(Some),
            Err(RecvTimeoutError::Timeout) => Ok(None),
            Err(RecvTimeoutError::Disconnected) => {
                // The exit status says more than a closed pipe; give it a moment to show.
                let mut status = "still running".to_owned();
                for _ in 0..50 {
                    match self.child.try_wait() {
                        Ok(None) => thread::sleep(Duration::from_millis(10)),
                        Ok(Some(s)) => {
                            status = s.to_string();
                            break;
                        }
                        Err(e) => {
                            status = e.to_string();
                            break;
                        }
                    }
                }
                Err(format!(
                    "chromium closed the pipe while waiting for {waiting_for} ({status}); \
                     its stderr ends:\n{}",
                    self.stderr_tail()
                ))
            }
        }
    }

    /// Records what an event says about the page.
    fn observe(&mut self, msg: &Value) -> Result<(), String> {
        let Some(method) = msg["method"].as_str() else {
            return Ok(());
        };
        if self.session.is_none() || msg["sessionId"].as_str() != self.session.as_deref() {
            return Ok(());
        }
        let p = &msg["params"];
        match method {
            "Runtime.consoleAPICalled" if p["type"] == "error" || p["type"] == "assert" => {
                let args: Vec<String> = p["args"]
                    .as_array()
                    .map(|a| a.iter().map(remote_object_text).collect())
                    .unwrap_or_default();
                self.console_errors.push(format!(
                    "console.{}: {}",
                    p["type"].as_str().unwrap_or("error"),
                    args.join(" ")
                ));
            }
            "Runtime.exceptionThrown" => {
                let d = &p["exceptionDetails"];
                // The description carries the message and the stack; the message is enough.
                let text = d["exception"]["description"]
                    .as_str()
                    .and_then(|s| s.lines().next())
                    .or_else(|| d["text"].as_str())
                    .unwrap_or("unknown exception");
                let line = d["lineNumber"].as_u64().map_or(0, |l| l + 1);
                self.console_errors.push(format!(
                    "uncaught {text} ({}:{line})",
                    d["url"].as_str().unwrap_or("?")
                ));
            }
            "Log.entryAdded" if p["entry"]["level"] == "error" => {
                let e = &p["entry"];
                let mut text = e["text"].as_str().unwrap_or("").to_owned();
                if let Some(url) = e["url"].as_str() {
                    let _ = write!(text, " ({url})");
                }
                self.console_errors.push(text);
            }
            "Network.requestWillBeSent" => {
                if let (Some(id), Some(url)) =
                    (p["requestId"].as_str(), p["request"]["url"].as_str())
                {
                    self.request_urls.insert(id.to_owned(), url.to_owned());
                }
            }
            // Cancelled loads are the page's own doing (navigation, lazy images), not failures.
            "Network.loadingFailed" if p["canceled"] != true => {
                let url = p["requestId"]
                    .as_str()
                    .and_then(|id| self.request_urls.get(id))
                    .map_or("?", String::as_str);
                let err = p["errorText"].as_str().unwrap_or("unknown error");
                self.failed_loads.push(format!("{url}: {err}"));
            }
            "Network.responseReceived" => {
                let r = &p["response"];
                if r["status"].as_u64().is_some_and(|s| s >= 400) {
                    self.failed_loads.push(format!(
                        "{}: HTTP {}",
                        r["url"].as_str().unwrap_or("?"),
                        r["status"]
                    ));
                }
            }
            "Page.loadEventFired" => self.loaded = true,
            "Inspector.targetCrashed" => self.crashed = true,
            _ => {}
        }
        if self.crashed {
            return Err(format!(
                "the page crashed; stderr ends:\n{}",
                self.stderr_tail()
            ));
        }
        Ok(())
    }

    fn stderr_tail(&self) -> String {
        self.stderr_tail
            .lock()
            .map(|t| t.iter().map(String::as_str).collect::<Vec<_>>().join("\n"))
            .unwrap_or_default()
    }

    /// Asks the browser to quit, and kills it if it does not.
    fn close(&mut self) {
        let _ = self.call(None, "Browser.close", json!({}));
        let until = Instant::now() + CLOSE_GRACE;
        while Instant::now() < until {
            if !matches!(self.child.try_wait(), Ok(None)) {
                self.exited = true;
                return;
            }
            thread::sleep(Duration::from_millis(20));
        }
    }
}

impl Drop for Cdp {
    fn drop(&mut self) {
        if !self.exited && matches!(self.child.try_wait(), Ok(None)) {
            // The whole group: killing only the main process can leave renderers behind.
            let _ = Command::new("kill")
                .args(["-KILL", "--", &format!("-{}", self.child.id())])
                .stderr(Stdio::null())
                .status();
            let _ = self.child.kill();
        }
        let _ = self.child.wait();
        wake_reader(&self.from_path);
    }
}

/// Lets the reader thread end if chromium never opened its end: the thread then still waits
/// in open(); a read+write open wakes it, and closing that gives it EOF.
fn wake_reader(from_path: &Path) {
    drop(OpenOptions::new().read(true).write(true).open(from_path));
}

/// Reader thread: one parsed message per NUL-terminated chunk of fd 4, until EOF.
fn read_messages(path: &Path, tx: &mpsc::Sender<Result<Value, String>>) {
    // Blocks until the shell opens its end for writing (or Drop wakes it).
    let file = match File::open(path) {
        Ok(f) => f,
        Err(e) => {
            let _ = tx.send(Err(format!("cannot open {}: {e}", path.display())));
            return;
        }
    };
    let mut reader = BufReader::new(file);
    let mut buf = Vec::new();
    loop {
        buf.clear();
        match reader.read_until(0, &mut buf) {
            Ok(0) => return,
            Ok(_) => {
                if buf.last() == Some(&0) {
                    buf.pop();
                }
                if buf.is_empty() {
                    continue;
                }
                let msg = serde_json::from_slice(&buf).map_err(|e| {
                    format!(
                        "chromium sent bad JSON ({e}): {}",
                        String::from_utf8_lossy(&buf[..buf.len().min(200)])
                    )
                });
                if tx.send(msg).is_err() {
                    return;
                }
            }
            Err(e) => {
                let _ = tx.send(Err(format!("reading from chromium: {e}")));
                return;
            }
        }
    }
}

fn drain_stderr(stderr: std::process::ChildStderr, tail: &Mutex<VecDeque<String>>) {
    let mut reader = BufReader::new(stderr);
    let mut line = Vec::new();
    while reader.read_until(b'\n', &mut line).is_ok_and(|n| n > 0) {
        if let Ok(mut t) = tail.lock() {
            if t.len() == STDERR_TAIL {
                t.pop_front();
            }
            t.push_back(String::from_utf8_lossy(&line).trim_end().to_owned());
        }
        line.clear();
    }
}

/// Text of a console argument as the DevTools console would show it.
fn remote_object_text(v: &Value) -> String {
    match v.get("value") {
        Some(Value::String(s)) => s.clone(),
        Some(other) => other.to_string(),
        None => v["unserializableValue"]
            .as_str()
            .or_else(|| v["description"].as_str())
            .unwrap_or("?")
            .to_owned(),
    }
}

/// `file://` URL of an absolute path, percent-encoding all but unreserved bytes and `/`.
fn file_url(path: &Path) -> String {
    let mut url = String::from("file://");
    for &b in path.as_os_str().as_bytes() {
        if b.is_ascii_alphanumeric() || b"/-._~".contains(&b) {
            url.push(char::from(b));
        } else {
            let _ = write!(url, "%{b:02X}");
        }
    }
    url
}

/// Standard base64 (the screenshot), so that no crate is needed for one call.
fn base64_decode(text: &str) -> Result<Vec<u8>, String> {
    let mut out = Vec::with_capacity(text.len() / 4 * 3);
    let (mut acc, mut bits) = (0u32, 0u32);
    for c in text.bytes() {
        let v = match c {
            b'A'..=b'Z' => c - b'A',
            b'a'..=b'z' => c - b'a' + 26,
            b'0'..=b'9' => c - b'0' + 52,
            b'+' => 62,
            b'/' => 63,
            b'=' => break,
            b'\r' | b'\n' => continue,
            _ => return Err(format!("bad base64 byte {c:#04x}")),
        };
        acc = (acc << 6) | u32::from(v);
        bits += 6;
        if bits >= 8 {
            bits -= 8;
            out.push((acc >> bits) as u8);
            acc &= (1 << bits) - 1;
        }
    }
    Ok(out)
}

const PNG_SIGNATURE: &[u8] = b"\x89PNG\r\n\x1a\n";

/// A 1×1 PNG, as base64 so the decoder is exercised too.
const TINY_PNG: &str = "iVBORw0KGgoAAAANSUhEUgAAAAEAAAABCAYAAAAfFcSJAAAADUlEQVR42mNkYPhfDwAChwGA60e6kgAAAABJRU5ErkJggg==";

/// Width and height from a PNG's IHDR chunk.
fn png_size(png: &[u8]) -> (u32, u32) {
    assert!(png.starts_with(PNG_SIGNATURE), "not a PNG");
    let be = |at: usize| u32::from_be_bytes(png[at..at + 4].try_into().unwrap());
    (be(16), be(20))
}

#[test]
fn broken_page_reports_every_kind_of_error() {
    let Some(browser) = chromium() else { return };
    let dir = tempfile::tempdir().unwrap();
    let html = dir.path().join("broken page.html");
    std::fs::write(
        &html,
        r#"<!doctype html><html><head><meta charset="utf-8"><title>broken</title></head>
<body><h1>Broken</h1><img src="missing.png" alt="gone">
<script>console.error("boom"); throw new Error("kaboom");</script></body></html>"#,
    )
    .unwrap();
    let start = Instant::now();
    let check = check_page(&browser, &html).unwrap_or_else(|e| panic!("{e}"));
    eprintln!("check_page took {:?}: {check:#?}", start.elapsed());
    assert!(!check.is_clean());
    let has = |list: &[String], needle: &str| list.iter().any(|s| s.contains(needle));
    assert!(
        has(&check.console_errors, "console.error: boom"),
        "{check:#?}"
    );
    assert!(has(&check.console_errors, "kaboom"), "{check:#?}");
    assert!(
        has(&check.console_errors, "ERR_FILE_NOT_FOUND"),
        "{check:#?}"
    );
    assert!(
        has(&check.failed_loads, "missing.png: net::ERR_FILE_NOT_FOUND"),
        "{check:#?}"
    );
    assert!(has(&check.broken_images, "missing.png"), "{check:#?}");
    assert!(check.screenshot_png.starts_with(PNG_SIGNATURE));
}

#[test]
fn clean_page_is_clean_with_full_page_screenshot() {
    let Some(browser) = chromium() else { return };
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("dot.png"), base64_decode(TINY_PNG).unwrap()).unwrap();
    let html = dir.path().join("clean.html");
    std::fs::write(
        &html,
        r#"<!doctype html><html><head><meta charset="utf-8"><title>clean</title></head>
<body style="margin:0"><img src="dot.png" width="40" height="40" alt="dot">
<div style="height:3000px;background:linear-gradient(#fff,#36c)"></div>
<script>console.log("fine"); console.warn("only a warning");</script></body></html>"#,
    )
    .unwrap();
    let start = Instant::now();
    let check = check_page(&browser, &html).unwrap_or_else(|e| panic!("{e}"));
    eprintln!("check_page took {:?}", start.elapsed());
    assert!(check.is_clean(), "{check:#?}");
    let (w, h) = png_size(&check.screenshot_png);
    assert_eq!(w, PAGE_WIDTH);
    // Taller than the 800 px viewport: the whole page was captured.
    assert!(h >= 3000, "screenshot is {w}×{h}");
}

#[test]
fn bad_input_is_an_error_not_a_panic_or_a_hang() {
    let dir = tempfile::tempdir().unwrap();
    let html = dir.path().join("page.html");
    std::fs::write(&html, "<p>hi</p>").unwrap();
    let start = Instant::now();
    let err = check_page(Path::new("/nonexistent/chromium"), &html).unwrap_err();
    assert!(err.contains("chromium"), "{err}");
    assert!(
        start.elapsed() < Duration::from_secs(10),
        "took {:?}",
        start.elapsed()
    );
    let Some(browser) = chromium() else { return };
    let err = check_page(&browser, &dir.path().join("absent.html")).unwrap_err();
    assert!(err.contains("absent.html"), "{err}");
}

#[test]
fn hung_page_times_out_and_the_browser_is_killed() {
    let Some(browser) = chromium() else { return };
    let dir = tempfile::tempdir().unwrap();
    let html = dir.path().join("spin.html");
    // Spinning in a script blocks the load event for good.
    std::fs::write(&html, "<p>spin</p><script>for (;;) {}</script>").unwrap();
    let start = Instant::now();
    let mut group = None;
    let err = check_page_watched(&browser, &html, Duration::from_secs(3), &mut group).unwrap_err();
    assert!(err.contains("timed out"), "{err}");
    assert!(
        start.elapsed() < Duration::from_secs(10),
        "took {:?}",
        start.elapsed()
    );
    let group = group.expect("the browser started");
    // A kill takes effect soon, not at once: give the group a few seconds to empty.
    let start = Instant::now();
    let mut left = living_in_group(group);
    while !left.is_empty() && start.elapsed() < Duration::from_secs(5) {
        thread::sleep(Duration::from_millis(50));
        left = living_in_group(group);
    }
    assert!(
        left.is_empty(),
        "still running from the browser's group: {left:?}"
    );
}

#[test]
fn a_browser_that_never_answers_is_killed_with_its_children() {
    // Chromium quits by itself when its pipe closes; a browser that does not (hung,
    // or one that started helpers of its own) must still be gone when the check ends.
    let dir = tempfile::tempdir().unwrap();
    let fake = dir.path().join("deaf-browser");
    std::fs::write(&fake, "#!/bin/sh\nsleep 300 &\nsleep 300\n").unwrap();
    std::fs::set_permissions(&fake, std::fs::Permissions::from_mode(0o755)).unwrap();
    let html = dir.path().join("page.html");
    std::fs::write(&html, "<p>hello</p>").unwrap();
    let mut group = None;
    let err = check_page_watched(&fake, &html, Duration::from_secs(2), &mut group).unwrap_err();
    assert!(err.contains("timed out"), "{err}");
    let group = group.expect("the browser started");
    let start = Instant::now();
    let mut left = living_in_group(group);
    while !left.is_empty() && start.elapsed() < Duration::from_secs(5) {
        thread::sleep(Duration::from_millis(50));
        left = living_in_group(group);
    }
    assert!(
        left.is_empty(),
        "still running from the browser's group: {left:?}"
    );
}

/// The processes of group `group` that are not zombies, as `pid command`.
fn living_in_group(group: u32) -> Vec<String> {
    let Ok(entries) = std::fs::read_dir("/proc") else {
        return Vec::new();
    };
    entries
        .flatten()
        .filter_map(|e| {
            let pid: u32 = e.file_name().to_str()?.parse().ok()?;
            let stat = std::fs::read_to_string(e.path().join("stat")).ok()?;
            // `pid (comm) state ppid pgrp …`: the command may hold spaces, not `)`.
            let (head, rest) = stat.rsplit_once(')')?;
            let mut fields = rest.split_whitespace();
            let state = fields.next()?;
            let pgrp: u32 = fields.nth(1)?.parse().ok()?;
            let command = head.split_once('(')?.1;
            (pgrp == group && state != "Z").then(|| format!("{pid} {command}"))
        })
        .collect()
}

#[test]
fn base64_round_trips_known_text() {
    assert_eq!(base64_decode("aGVsbG8gd29ybGQ=").unwrap(), b"hello world");
    assert_eq!(base64_decode("YQ==").unwrap(), b"a");
    assert_eq!(base64_decode("").unwrap(), b"");
    assert!(base64_decode("a*b").is_err());
}
