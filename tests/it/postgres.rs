//! A real PostgreSQL server on loopback for the queue's tests, started once per test
//! binary (Debian's `postgresql` package: `initdb` into a temporary folder, then the
//! server on a free port, as the `postgres` user when the tests run as root). It goes
//! when the binary exits (`PR_SET_PDEATHSIG`). Without the package the tests skip,
//! unless `CLEAVE_REQUIRE_POSTGRES` says they may not.

use std::os::unix::process::CommandExt;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

use crate::hosts::free_port;

/// A running server.
pub(crate) struct Postgres {
    /// Its port on 127.0.0.1.
    pub(crate) port: u16,
    _data: tempfile::TempDir,
}

impl Postgres {
    /// A URL for a fresh database of its own, so tests do not see each other's jobs.
    pub(crate) fn database(&self, name: &str) -> String {
        let admin = format!(
            "host=127.0.0.1 port={} user=cleave dbname=postgres",
            self.port
        );
        let out = Command::new("psql")
            .args([&admin, "-q", "-v", "ON_ERROR_STOP=1"])
            .args(["-c", &format!("DROP DATABASE IF EXISTS {name}")])
            .args(["-c", &format!("CREATE DATABASE {name}")])
            .output()
            .expect("psql");
        assert!(out.status.success(), "{out:?}");
        format!("postgres://cleave@127.0.0.1:{}/{name}", self.port)
    }
}

fn binaries() -> Option<PathBuf> {
    let mut found: Vec<PathBuf> = std::fs::read_dir("/usr/lib/postgresql")
        .ok()?
        .flatten()
        .map(|e| e.path().join("bin"))
        .filter(|b| b.join("initdb").is_file())
        .collect();
    found.sort();
    found.pop()
}

/// The shared server, or `None` (a skip) where PostgreSQL is not installed.
pub(crate) fn postgres() -> Option<&'static Postgres> {
    static SERVER: OnceLock<Option<Postgres>> = OnceLock::new();
    SERVER.get_or_init(start).as_ref()
}

fn start() -> Option<Postgres> {
    let Some(bin) = binaries() else {
        assert!(
            std::env::var_os("CLEAVE_REQUIRE_POSTGRES").is_none(),
            "CLEAVE_REQUIRE_POSTGRES is set but PostgreSQL is not installed (apt install postgresql)"
        );
        eprintln!("SKIPPED: PostgreSQL is not installed (apt install postgresql)");
        return None;
    };
    let data = tempfile::tempdir().unwrap();
    // PostgreSQL will not run as root: the postgres user owns the data then.
    let user = (unsafe { libc::geteuid() } == 0).then(|| {
        let pw = unsafe { libc::getpwnam(c"postgres".as_ptr()) };
        assert!(
            !pw.is_null(),
            "running as root, and there is no postgres user"
        );
        unsafe { ((*pw).pw_uid, (*pw).pw_gid) }
    });
    if let Some((uid, gid)) = user {
        std::os::unix::fs::chown(data.path(), Some(uid), Some(gid)).unwrap();
    }
    let as_user = |mut c: Command| {
        if let Some((uid, gid)) = user {
            c.uid(uid).gid(gid);
        }
        c
    };
    let dir = data.path().join("db");
    let mut initdb = Command::new(bin.join("initdb"));
    initdb
        .args(["-A", "trust", "-U", "cleave", "--no-sync", "-D"])
        .arg(&dir)
        .stdout(Stdio::null());
    let out = as_user(initdb).output().expect("initdb");
    assert!(out.status.success(), "initdb: {out:?}");
    let port = free_port();
    let mut server = Command::new(bin.join("postgres"));
    server
        .arg("-D")
        .arg(&dir)
        .args(["-p", &port.to_string(), "-c", "listen_addresses=127.0.0.1"])
        .arg("-k")
        .arg(data.path())
        .args(["-c", "fsync=off"])
        .stdout(Stdio::null())
        .stderr(Stdio::null());
    let mut server = as_user(server);
    // SAFETY: prctl only sets a flag of the new process; it runs after the user is
    // changed, which would otherwise clear it.
    unsafe {
        server.pre_exec(|| {
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
            Ok(())
        });
    }
    spawn_for_the_binary(server);
    let start = Instant::now();
    while std::net::TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "PostgreSQL did not listen in 30 s"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    Some(Postgres { port, _data: data })
}

/// Starts `command` from a thread that never ends, so that the child's death signal
/// fires only when the test binary exits.
fn spawn_for_the_binary(mut command: Command) {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(command.spawn().map(|_| ()));
        loop {
            std::thread::park();
        }
    });
    rx.recv().unwrap().expect("cannot start PostgreSQL");
}
