//! The record's connectors: each connector, the pins to print, every joint, and the
//! pins an assembly step presses in.

use serde::{Deserialize, Serialize};

/// Pins of one size pressed into one piece at an assembly step.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StepPins {
    /// How many.
    pub count: usize,
    /// Their diameter (mm).
    pub diameter_mm: f64,
    /// Their file (relative to the result folder).
    pub pin: String,
    /// The piece (already in place) they go into first.
    pub into: usize,
    /// The cut they cross.
    pub cut: usize,
}

/// One connector: a pin in matching holes of two pieces.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ConnectorRecord {
    /// Its number (from 1).
    pub id: usize,
    /// The cut it crosses (from 1).
    pub cut: usize,
    /// The two pieces (from 1): `a` on the cut's negative side, then `b`.
    pub pieces: [usize; 2],
    /// Centre of the holes' openings on the cut plane, in the model's frame (mm).
    pub position: [f64; 3],
    /// Unit axis from `a` into `b`.
    pub axis: [f64; 3],
    /// Pin diameter (mm).
    pub diameter_mm: f64,
    /// How far the pin goes into `a` and into `b` (mm).
    pub depth_mm: [f64; 2],
    /// Radial clearance of the holes (mm).
    pub clearance_mm: f64,
    /// The pin's file (relative to the result folder).
    pub pin: String,
}

/// One size of pin.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PinRecord {
    /// Its STL (one pin), relative to the result folder.
    pub file: String,
    /// How many to print.
    pub count: usize,
    /// Diameter across the corners (mm).
    pub diameter_mm: f64,
    /// Length (mm).
    pub length_mm: f64,
}

/// One joint between two pieces.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct JointRecord {
    /// The cut (from 1).
    pub cut: usize,
    /// The pieces (from 1), as in [`ConnectorRecord::pieces`].
    pub pieces: [usize; 2],
    /// Area of the shared face (mm²).
    pub area_mm2: f64,
    /// Connectors in it; 0 when it can only be glued.
    pub connectors: usize,
}
