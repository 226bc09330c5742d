//! Integration tests: one binary (faster to link), one module per area.

/// Shared test meshes and helpers.
mod util;

/// `cleave decompose` on several models: folders, result names, failures, JSON lines.
mod batch;
/// Real headless chromium: console errors, failed loads, broken images, screenshots.
mod browser;
/// The `cleave` binary: inspect, orient, cut, exit codes, bad input.
mod cli;
/// `cleave check-config`: the example configuration, broken files.
mod config;
/// Connectors on real meshes: holes, pins, walls, overhang.
mod connectors;
/// The daemon on real folders: dropping, slow writers, broken files, kills, many files.
mod daemon;
/// Every job ends in one place: crash points, a second daemon, long names, full disks,
/// unwritable folders, infeasible and tiny models.
mod daemon_failures;
/// Decomposition end to end: known answers, reassembly, determinism, build volume.
mod decompose;
/// The farm: two simulated printers, plates by size, a SIGKILL mid-print.
mod farm;
/// Models as 3MF and OBJ, the 3MF project, broken files in those formats.
mod formats;
/// Geometry invariants on the real meshes: cuts stay closed, volumes add up, known answers.
mod geometry;
/// Real OctoPrint and Moonraker servers on loopback, started once per test binary.
mod hosts;
/// The real Moonraker without Klipper: upload, job queue, a farm around it.
mod moonraker;
/// The real OctoPrint: the client, wrong keys, hosts down, the daemon through it.
mod octoprint;
/// A real PostgreSQL on loopback, started once per test binary.
mod postgres;
/// The printer host against the simulated firmware: fault mixes, `cleave print`.
mod printer;
/// A simulated Marlin/Klipper/RRF firmware on a real pseudo-terminal, for the printer tests.
mod printer_sim;
/// The shared queue against the real PostgreSQL.
mod queue;
/// Models that are almost solids: repaired, reported, cut into closed pieces.
mod repair;
/// Daemons sharing one queue, killed at random and the database stopped meanwhile.
mod shared_queue;
/// The assembly sheet: pictures, steps, engraved numbers, a real browser.
mod sheet;
/// Real PrusaSlicer: `cleave verify`, support saved, failing slicers, drop to printer.
mod slicer;
/// The systemd unit: hardening keys, `systemd-analyze verify`.
mod systemd;
/// The status page and HTTP API: Chromium, uploads, tokens, limits, metrics.
mod web;
