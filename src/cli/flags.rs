//! Value parsers that check a flag against its limit in `cleave::settings::limits`, the
//! constant its TOML key is checked against, so both refuse a value by the same rule.
//!
//! A refusal is a usage error (exit 2) naming the flag, the range and what was given:
//! `--max-cuts must be between 0 and 32 (got 100)`. Each numeric flag also takes
//! negative numbers as values, so `--seed -1` is refused for its value rather than
//! taken for an unknown flag.

use std::ffi::OsStr;
use std::fmt;
use std::marker::PhantomData;

use clap::builder::TypedValueParser;
use clap::error::ErrorKind;
use clap::{Arg, Command};
use cleave::settings::limits::{self, Count, OutOfRange, Span};

use super::parse_vec3;

/// A whole number in `limit`, as the type `T` of the flag's field.
pub(crate) fn whole<T>(limit: Count) -> Whole<T> {
    Whole {
        limit,
        ty: PhantomData,
    }
}

/// A real number in `limit`.
pub(crate) fn number(limit: Span) -> Number {
    Number { limit }
}

/// Three lengths `X,Y,Z`, each a side of a build volume.
pub(crate) fn build_volume() -> BuildVolume {
    BuildVolume
}

/// The parser [`whole`] returns.
#[derive(Clone, Copy)]
pub(crate) struct Whole<T> {
    limit: Count,
    ty: PhantomData<fn() -> T>,
}

impl<T> TypedValueParser for Whole<T>
where
    T: TryFrom<u64> + Clone + Send + Sync + 'static,
{
    type Value = T;

    fn parse_ref(&self, cmd: &Command, arg: Option<&Arg>, value: &OsStr) -> Result<T, clap::Error> {
        let given = value.to_string_lossy();
        // Wider than u64, so that "-1" is a number out of range, not "not a number".
        let n: i128 = given.parse().map_err(|_| {
            let why = format_args!("must be a whole number {}", self.limit);
            refuse(cmd, arg, why, &given)
        })?;
        u64::try_from(n)
            .map_err(|_| OutOfRange::of(&self.limit))
            .and_then(|n| self.limit.check(n))
            .and_then(|n| T::try_from(n).map_err(|_| OutOfRange::of(&self.limit)))
            .map_err(|e| refuse(cmd, arg, e, &given))
    }
}

/// The parser [`number`] returns.
#[derive(Clone, Copy)]
pub(crate) struct Number {
    limit: Span,
}

impl TypedValueParser for Number {
    type Value = f64;

    fn parse_ref(
        &self,
        cmd: &Command,
        arg: Option<&Arg>,
        value: &OsStr,
    ) -> Result<f64, clap::Error> {
        let given = value.to_string_lossy();
        let x: f64 = given.parse().map_err(|_| {
            let why = format_args!("must be a number {}", self.limit);
            refuse(cmd, arg, why, &given)
        })?;
        self.limit.check(x).map_err(|e| refuse(cmd, arg, e, &given))
    }
}

/// A build volume given on the command line, shown as it is typed (`250,210,210`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct Lengths(pub [f64; 3]);

impl fmt::Display for Lengths {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let [x, y, z] = self.0;
        write!(f, "{x},{y},{z}")
    }
}

/// The parser [`build_volume`] returns.
#[derive(Clone, Copy)]
pub(crate) struct BuildVolume;

impl TypedValueParser for BuildVolume {
    type Value = Lengths;

    fn parse_ref(
        &self,
        cmd: &Command,
        arg: Option<&Arg>,
        value: &OsStr,
    ) -> Result<Lengths, clap::Error> {
        let given = value.to_string_lossy();
        let refused = |e: OutOfRange| refuse(cmd, arg, e, &given);
        let mm = parse_vec3(&given).map_err(|_| {
            refused(OutOfRange {
                expected: format!("X,Y,Z: three lengths, each {}", limits::BUILD_VOLUME_MM),
            })
        })?;
        limits::check_build_volume(mm).map(Lengths).map_err(refused)
    }
}

/// A usage error: `--flag must be … (got …)`, then clap's usage line.
fn refuse(cmd: &Command, arg: Option<&Arg>, why: impl fmt::Display, given: &str) -> clap::Error {
    let flag = arg
        .and_then(Arg::get_long)
        .map_or_else(|| "the value".to_string(), |long| format!("--{long}"));
    let message = format!("{flag} {why} (got {given})");
    clap::Error::raw(ErrorKind::ValueValidation, message).format(&mut cmd.clone())
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::*;

    #[derive(Parser, Debug)]
    struct Flags {
        #[arg(long, default_value_t = 6, allow_negative_numbers = true,
              value_parser = whole::<usize>(limits::MAX_CUTS))]
        max_cuts: usize,
        #[arg(long, default_value_t = 1, allow_negative_numbers = true,
              value_parser = whole::<u64>(limits::SEED))]
        seed: u64,
        #[arg(long, default_value_t = 0.1, allow_negative_numbers = true,
              value_parser = number(limits::SIMPLIFY))]
        simplify: f64,
        #[arg(long, default_value_t = Lengths([250.0, 210.0, 210.0]),
              allow_hyphen_values = true, value_parser = build_volume())]
        build_volume: Lengths,
    }

    /// The first line of the usage error `args` give.
    fn refusal(args: &[&str]) -> String {
        let e = Flags::try_parse_from([&["t"], args].concat()).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::ValueValidation, "{e}");
        assert!(e.use_stderr());
        let text = e.to_string();
        text.lines().next().unwrap().to_string()
    }

    #[test]
    fn each_refusal_names_the_flag_the_range_and_the_value() {
        for (args, line) in [
            (
                &["--max-cuts", "100"][..],
                "error: --max-cuts must be between 0 and 32 (got 100)",
            ),
            (
                &["--max-cuts", "-1"],
                "error: --max-cuts must be between 0 and 32 (got -1)",
            ),
            (
                &["--max-cuts", "1.5"],
                "error: --max-cuts must be a whole number between 0 and 32 (got 1.5)",
            ),
            (
                &["--seed", "-1"],
                "error: --seed must be between 0 and 18446744073709551615 (got -1)",
            ),
            (
                &["--seed", "18446744073709551616"],
                "error: --seed must be between 0 and 18446744073709551615 \
                 (got 18446744073709551616)",
            ),
            (
                &["--simplify", "-0.5"],
                "error: --simplify must be in (0, 1] (got -0.5)",
            ),
            (
                &["--simplify", "nan"],
                "error: --simplify must be in (0, 1] (got nan)",
            ),
            (
                &["--simplify", "half"],
                "error: --simplify must be a number in (0, 1] (got half)",
            ),
            (
                &["--build-volume", "250,0,210"],
                "error: --build-volume must be three lengths, each in (0, 10000] mm \
                 (got 250,0,210)",
            ),
            (
                &["--build-volume", "-250,210,210"],
                "error: --build-volume must be three lengths, each in (0, 10000] mm \
                 (got -250,210,210)",
            ),
            (
                &["--build-volume", "250,210"],
                "error: --build-volume must be X,Y,Z: three lengths, each in (0, 10000] mm \
                 (got 250,210)",
            ),
        ] {
            assert_eq!(refusal(args), line, "{args:?}");
        }
    }

    #[test]
    fn the_ends_of_each_range_and_the_defaults_are_taken() {
        let f = Flags::try_parse_from(["t"]).unwrap();
        assert_eq!((f.max_cuts, f.seed, f.simplify), (6, 1, 0.1));
        assert_eq!(f.build_volume, Lengths([250.0, 210.0, 210.0]));
        let f = Flags::try_parse_from([
            "t",
            "--max-cuts",
            "0",
            "--seed",
            "18446744073709551615",
            "--simplify",
            "1",
            "--build-volume",
            "10000,0.5,1",
        ])
        .unwrap();
        assert_eq!((f.max_cuts, f.seed, f.simplify), (0, u64::MAX, 1.0));
        assert_eq!(f.build_volume, Lengths([10000.0, 0.5, 1.0]));
        assert_eq!(Lengths([250.0, 210.5, 210.0]).to_string(), "250,210.5,210");
    }
}
