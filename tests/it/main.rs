//! Integration tests: one binary (faster to link), one module per area.

/// Shared test meshes and helpers.
mod util;

/// Real headless chromium: console errors, failed loads, broken images, screenshots.
mod browser;
/// The `cleave` binary: inspect, orient, cut, exit codes, bad input.
mod cli;
/// Decomposition end to end: known answers, reassembly, determinism, build volume.
mod decompose;
/// Geometry invariants on the real meshes: cuts stay closed, volumes add up, known answers.
mod geometry;
/// The assembly sheet: pictures, steps, engraved numbers, a real browser.
mod sheet;
