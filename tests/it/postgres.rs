//! A real PostgreSQL server on loopback for the queue's tests, started once per test
//! binary (Debian's `postgresql` package: `initdb` into a temporary folder, then the
//! server on a free port, as the `postgres` user when the tests run as root). It goes
//! when the binary exits (`PR_SET_PDEATHSIG`). Without the package the tests skip,
//! unless `CLEAVE_REQUIRE_POSTGRES` says they may not.

use std::os::unix::process::CommandExt;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::sync::{Mutex, OnceLock};
use std::time::{Duration, Instant};

use crate::hosts::free_port;

/// A running server.
pub(crate) struct Postgres {
    /// Its port on 127.0.0.1.
    pub(crate) port: u16,
    bin: PathBuf,
    user: Option<(u32, u32)>,
    /// The postmaster's process id while it runs.
    pid: Mutex<Option<i32>>,
    data: tempfile::TempDir,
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

    /// Runs `sql` in database `name`, as an operator would with psql.
    pub(crate) fn psql(&self, name: &str, sql: &str) {
        let out = Command::new("psql")
            .arg(format!(
                "host=127.0.0.1 port={} user=cleave dbname={name}",
                self.port
            ))
            .args(["-q", "-v", "ON_ERROR_STOP=1", "-c", sql])
            .output()
            .expect("psql");
        assert!(out.status.success(), "{out:?}");
    }

    /// Stops the server as an operator would (a fast shutdown: every connection is
    /// cut) and waits until it is gone.
    pub(crate) fn stop(&self) {
        let pid = self.pid.lock().unwrap().take().expect("running");
        unsafe {
            libc::kill(pid, libc::SIGINT);
            libc::waitpid(pid, std::ptr::null_mut(), 0);
        }
    }

    /// Starts the server and returns once it listens, which may be before it takes
    /// connections, as clients meet a server that has just been restarted.
    pub(crate) fn start_listening(&self) {
        let mut server = Command::new(self.bin.join("postgres"));
        server
            .arg("-D")
            .arg(self.data.path().join("db"))
            .args([
                "-p",
                &self.port.to_string(),
                "-c",
                "listen_addresses=127.0.0.1",
            ])
            .arg("-k")
            .arg(self.data.path())
            .args(["-c", "fsync=off"])
            .stdout(Stdio::null())
            .stderr(Stdio::null());
        if let Some((uid, gid)) = self.user {
            server.uid(uid).gid(gid);
        }
        // SAFETY: prctl only sets a flag of the new process; it runs after the user is
        // changed, which would otherwise clear it.
        unsafe {
            server.pre_exec(|| {
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
                Ok(())
            });
        }
        *self.pid.lock().unwrap() = Some(spawn_for_the_binary(server));
        wait_until("listen", || {
            std::net::TcpStream::connect(("127.0.0.1", self.port)).is_ok()
        });
    }

    /// Starts the server again on its port, with its data, after [`Postgres::stop`],
    /// and waits until it takes connections: listening is not yet taking them, until
    /// recovery ends it answers "the database system is starting up".
    pub(crate) fn start(&self) {
        self.start_listening();
        wait_until("take connections", || {
            Command::new(self.bin.join("pg_isready"))
                .args(["-q", "-h", "127.0.0.1", "-p", &self.port.to_string()])
                .status()
                .is_ok_and(|s| s.success())
        });
    }
}

/// Polls `done` every 50 ms; fails the test when PostgreSQL did not `what` in 30 s.
fn wait_until(what: &str, mut done: impl FnMut() -> bool) {
    let start = Instant::now();
    while !done() {
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "PostgreSQL did not {what} in 30 s"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

impl Drop for Postgres {
    fn drop(&mut self) {
        if self.pid.lock().unwrap().is_some() {
            self.stop();
        }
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
    SERVER.get_or_init(own_postgres).as_ref()
}

/// A server of the caller's own, which it may stop and start; `None` as [`postgres`].
pub(crate) fn own_postgres() -> Option<Postgres> {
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
    let mut initdb = Command::new(bin.join("initdb"));
    initdb
        .args(["-A", "trust", "-U", "cleave", "--no-sync", "-D"])
        .arg(data.path().join("db"))
        .stdout(Stdio::null());
    if let Some((uid, gid)) = user {
        initdb.uid(uid).gid(gid);
    }
    let out = initdb.output().expect("initdb");
    assert!(out.status.success(), "initdb: {out:?}");
    let server = Postgres {
        port: free_port(),
        bin,
        user,
        pid: Mutex::new(None),
        data,
    };
    server.start();
    Some(server)
}

/// Starts `command` from a thread that never ends, so that the child's death signal
/// fires only when the test binary exits; returns its process id.
fn spawn_for_the_binary(mut command: Command) -> i32 {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(command.spawn().map(|c| c.id() as i32));
        loop {
            std::thread::park();
        }
    });
    rx.recv().unwrap().expect("cannot start PostgreSQL")
}

/// A port in front of the server on `port` that, for `starting` from now, answers every
/// connection as a server that is still recovering would (FATAL 57P03), and then
/// passes connections through: a restart's window, made as long as a test needs.
pub(crate) fn starting_up_in_front(port: u16, starting: Duration) -> u16 {
    use std::io::{Read, Write};
    let listener = std::net::TcpListener::bind(("127.0.0.1", 0)).unwrap();
    let front = listener.local_addr().unwrap().port();
    let ready_at = Instant::now() + starting;
    std::thread::spawn(move || {
        for mut client in listener.incoming().flatten() {
            if Instant::now() < ready_at {
                // The startup message, then the server's refusal of it.
                let _ = client.read(&mut [0; 1024]);
                let mut fields = Vec::new();
                for (kind, text) in [
                    (b'S', "FATAL"),
                    (b'V', "FATAL"),
                    (b'C', "57P03"),
                    (b'M', "the database system is starting up"),
                ] {
                    fields.push(kind);
                    fields.extend_from_slice(text.as_bytes());
                    fields.push(0);
                }
                fields.push(0);
                let mut message = vec![b'E'];
                message.extend_from_slice(&(fields.len() as u32 + 4).to_be_bytes());
                message.extend_from_slice(&fields);
                let _ = client.write_all(&message);
                continue;
            }
            let Ok(server) = std::net::TcpStream::connect(("127.0.0.1", port)) else {
                continue;
            };
            for (mut from, mut to) in [
                (client.try_clone().unwrap(), server.try_clone().unwrap()),
                (server, client),
            ] {
                std::thread::spawn(move || {
                    let _ = std::io::copy(&mut from, &mut to);
                    let _ = to.shutdown(std::net::Shutdown::Both);
                });
            }
        }
    });
    front
}
