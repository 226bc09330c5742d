#!/usr/bin/env python3
"""Shared-queue throughput: 1, 2 and 3 daemons (one worker each, default settings
otherwise) on one PostgreSQL, working through the six 10 % meshes of ../shared
(each submitted --rounds times with `cleave submit`). Prints jobs per minute, the
mean time from submission to done, how busy the machine's cores were, and the
database's load from the daemons alone (pg_stat_statements, the bench's own polling
left out): statements and their execution time per job, and statements per second of
an idle daemon.

    cargo build --release && python3 scripts/queue_throughput.py [--rounds 2] [--workers 1,2,3]

Needs Debian's postgresql package (initdb and postgres under /usr/lib/postgresql).
"""
import argparse, glob, json, os, pwd, shutil, socket, subprocess, sys, tempfile, time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
BIN = os.path.join(ROOT, "target", "release", "cleave")
MESHES = os.path.join(ROOT, "..", "shared", "meshes", "decimated")
MODELS = ["bunny", "dolphin", "elephant", "fertility", "homer", "horse"]


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_postgres(tmp):
    bins = sorted(glob.glob("/usr/lib/postgresql/*/bin"))
    if not bins:
        sys.exit("PostgreSQL is not installed (apt install postgresql)")
    bin_dir = bins[-1]
    data = os.path.join(tmp, "pg")
    os.makedirs(data)
    demote = None
    if os.geteuid() == 0:
        pw = pwd.getpwnam("postgres")
        os.chown(data, pw.pw_uid, pw.pw_gid)

        def demote():
            os.setgid(pw.pw_gid)
            os.setuid(pw.pw_uid)

    subprocess.run([f"{bin_dir}/initdb", "-A", "trust", "-U", "cleave", "--no-sync",
                    "-D", f"{data}/db"], check=True, stdout=subprocess.DEVNULL, preexec_fn=demote)
    port = free_port()
    server = subprocess.Popen([f"{bin_dir}/postgres", "-D", f"{data}/db", "-p", str(port),
                               "-c", "listen_addresses=127.0.0.1", "-k", data,
                               "-c", "shared_preload_libraries=pg_stat_statements",
                               "-c", "pg_stat_statements.track=all"],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                              preexec_fn=demote)
    for _ in range(300):
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            break
        except OSError:
            time.sleep(0.1)
    return server, port


def psql(port, db, sql, user="bench"):
    out = subprocess.run(["psql", f"host=127.0.0.1 port={port} user={user} dbname={db}",
                          "-At", "-c", sql], check=True, capture_output=True, text=True)
    return out.stdout.strip()


def daemon_load(port, db):
    """Statements the daemons ran in `db` so far, and their execution time (ms)."""
    row = psql(port, db,
               "SELECT coalesce(sum(calls), 0), coalesce(sum(total_exec_time), 0) "
               "FROM pg_stat_statements WHERE userid = 'cleave'::regrole "
               "AND dbid = (SELECT oid FROM pg_database WHERE datname = current_database())")
    calls, ms = row.split("|")
    return int(calls), float(ms)


def cpu_busy():
    with open("/proc/stat") as f:
        fields = [int(x) for x in f.readline().split()[1:]]
    idle = fields[3] + fields[4]
    return sum(fields) - idle, sum(fields)


def run(port, n, rounds, tmp):
    db = f"bench{n}"
    psql(port, "postgres", f"CREATE DATABASE {db}", user="cleave")
    psql(port, db, "CREATE EXTENSION IF NOT EXISTS pg_stat_statements", user="cleave")
    url = f"postgres://cleave@127.0.0.1:{port}/{db}"
    outbox = os.path.join(tmp, f"outbox{n}")
    daemons = []
    for k in range(n):
        root = os.path.join(tmp, f"w{n}-{k}")
        os.makedirs(root)
        config = os.path.join(root, "cleave.toml")
        with open(config, "w") as f:
            f.write(f'root = "{root}"\n[queue]\nurl = "{url}"\noutbox = "{outbox}"\n'
                    f'worker = "w{k}"\n')
        log = open(os.path.join(root, "log"), "w")
        daemons.append(subprocess.Popen([BIN, "watch", "--config", config],
                                        stdout=subprocess.DEVNULL, stderr=log))
    time.sleep(2)
    files = [os.path.join(MESHES, f"{m}_10pct.stl") for m in MODELS] * rounds
    before = daemon_load(port, db)
    cpu_before = cpu_busy()
    start = time.monotonic()
    subprocess.run([BIN, "submit", "--config", config, *files], check=True,
                   stdout=subprocess.DEVNULL)
    while True:
        left = int(psql(port, db, "SELECT count(*) FROM cleave_jobs WHERE state IN ('queued', 'running')"))
        if left == 0:
            break
        time.sleep(0.5)
    wall = time.monotonic() - start
    cpu_after = cpu_busy()
    after = daemon_load(port, db)
    top = psql(port, db,
               "SELECT calls, left(regexp_replace(query, '\\s+', ' ', 'g'), 70) "
               "FROM pg_stat_statements WHERE userid = 'cleave'::regrole "
               "AND dbid = (SELECT oid FROM pg_database WHERE datname = current_database()) "
               "ORDER BY calls DESC LIMIT 8").splitlines()
    # Idle: every worker polling for a job that is not there.
    time.sleep(10)
    idle = daemon_load(port, db)
    for d in daemons:
        d.terminate()
        d.wait()
    jobs = len(files)
    failed = int(psql(port, db, "SELECT count(*) FROM cleave_jobs WHERE state = 'failed'"))
    per_job = psql(port, db, "SELECT avg(extract(epoch FROM finished - submitted)) FROM cleave_jobs")
    return {
        "workers": n,
        "jobs": jobs,
        "failed": failed,
        "wall_s": round(wall, 1),
        "jobs_per_min": round(jobs / wall * 60, 1),
        "mean_submit_to_done_s": round(float(per_job), 1),
        "cores_busy_pct": round(100 * (cpu_after[0] - cpu_before[0]) / (cpu_after[1] - cpu_before[1]), 1),
        "statements_per_job": round((after[0] - before[0]) / jobs, 1),
        "db_ms_per_job": round((after[1] - before[1]) / jobs, 2),
        "idle_statements_per_s_per_worker": round((idle[0] - after[0]) / 10 / n, 2),
        "top_statements": top,
    }


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--workers", default="1,2,3")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()
    tmp = tempfile.mkdtemp(prefix="cleave-queue-bench-")
    os.chmod(tmp, 0o755)
    server, port = start_postgres(tmp)
    psql(port, "postgres", "CREATE ROLE bench LOGIN SUPERUSER", user="cleave")
    try:
        results = [run(port, int(n), args.rounds, tmp) for n in args.workers.split(",")]
    finally:
        server.terminate()
        server.wait()
        shutil.rmtree(tmp, ignore_errors=True)
    if args.json:
        print(json.dumps(results, indent=2))
        return
    print("workers  jobs  failed  wall s  jobs/min  mean s  cores busy  statements/job  db ms/job  idle statements/s/worker")
    for r in results:
        print(f"{r['workers']:>7}  {r['jobs']:>4}  {r['failed']:>6}  {r['wall_s']:>6}  "
              f"{r['jobs_per_min']:>8}  {r['mean_submit_to_done_s']:>6}  "
              f"{r['cores_busy_pct']:>9} %  {r['statements_per_job']:>14}  "
              f"{r['db_ms_per_job']:>9}  {r['idle_statements_per_s_per_worker']:>24}")
    print("\nthe daemons' statements with the most calls, last run (calls | statement):")
    for line in results[-1]["top_statements"]:
        print("  " + line)


if __name__ == "__main__":
    main()
