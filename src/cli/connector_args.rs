//! The connector flags of `decompose`, `apply` and `verify`: each overrides its key of
//! `[connectors]` (or the default), checked against the same limit.

use clap::Args;
use cleave::connectors::{ConnectorKind, ConnectorOptions};
use cleave::settings::limits;

use super::flags;

/// Connector flags; each one left out keeps the configured value.
#[derive(Args, Clone, Debug, Default)]
pub(crate) struct ConnectorArgs {
    /// Dowel pins in matching holes in every joint, or none (glue).
    #[arg(long, value_enum, value_name = "KIND")]
    connectors: Option<KindArg>,
    /// Pin diameter (mm); by default it grows with the joint (3–10 mm).
    #[arg(long, value_name = "MM", allow_negative_numbers = true,
          value_parser = flags::number(limits::CONNECTOR_DIAMETER_MM))]
    connector_diameter: Option<f64>,
    /// Radial clearance of the holes (mm): raise it when pins are too tight.
    #[arg(long, value_name = "MM", allow_negative_numbers = true,
          value_parser = flags::number(limits::CONNECTOR_CLEARANCE_MM))]
    connector_clearance: Option<f64>,
    /// Depth clearance over both holes (mm), so a pin never bottoms out.
    #[arg(long, value_name = "MM", allow_negative_numbers = true,
          value_parser = flags::number(limits::CONNECTOR_DEPTH_CLEARANCE_MM))]
    connector_depth_clearance: Option<f64>,
    /// Least wall around a hole (mm).
    #[arg(long, value_name = "MM", allow_negative_numbers = true,
          value_parser = flags::number(limits::CONNECTOR_MIN_WALL_MM))]
    connector_min_wall: Option<f64>,
    /// Most connectors in one joint.
    #[arg(long, value_name = "N", allow_negative_numbers = true,
          value_parser = flags::whole::<u32>(limits::CONNECTOR_MAX_PER_JOINT))]
    connectors_per_joint: Option<u32>,
}

#[derive(Clone, Copy, Debug, clap::ValueEnum)]
enum KindArg {
    /// Pins in matching holes.
    Dowel,
    /// No connectors.
    None,
}

impl ConnectorArgs {
    /// `base` with the flags given applied.
    pub(crate) fn apply(&self, base: ConnectorOptions) -> ConnectorOptions {
        ConnectorOptions {
            kind: match self.connectors {
                Some(KindArg::Dowel) => ConnectorKind::Dowel,
                Some(KindArg::None) => ConnectorKind::None,
                None => base.kind,
            },
            diameter_mm: self.connector_diameter.or(base.diameter_mm),
            clearance_mm: self.connector_clearance.unwrap_or(base.clearance_mm),
            depth_clearance_mm: self
                .connector_depth_clearance
                .unwrap_or(base.depth_clearance_mm),
            min_wall_mm: self.connector_min_wall.unwrap_or(base.min_wall_mm),
            max_per_joint: self.connectors_per_joint.unwrap_or(base.max_per_joint),
        }
    }
}
