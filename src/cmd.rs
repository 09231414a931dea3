//! The commands, one file each: what the user typed in, the core and the twin at work, the report out.

pub mod detect;
pub mod evaluate;
pub mod export;
pub mod fidelity;
pub mod pose;
pub mod record;
pub mod refine_target;
pub mod render;
pub mod run;
pub mod serve;
pub mod sweep;
pub mod target;
pub mod track;
pub mod train;

use std::marker::PhantomData;

use clap::builder::{PossibleValue, TypedValueParser};
use millpose_core::names::Named;

/// An error that ends the program with its own exit status, after its message: a command that did its work
/// but has something to report (a sweep with failed jobs ends with 2).
#[derive(Debug)]
pub struct Exit {
    /// The exit status.
    pub code: u8,
    /// What to say.
    pub message: String,
}

impl std::fmt::Display for Exit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for Exit {}

/// A clap parser for a named enum of the core (a method, a junction mode, ...): its names listed in
/// `--help`, a wrong one refused with the core's message, which lists them.
pub fn named<T: Named + Clone + Send + Sync>() -> NamedParser<T> {
    NamedParser(PhantomData)
}

/// See [`named`].
#[derive(Clone, Copy, Debug)]
pub struct NamedParser<T>(PhantomData<T>);

impl<T: Named + Clone + Send + Sync> TypedValueParser for NamedParser<T> {
    type Value = T;

    fn parse_ref(
        &self,
        _cmd: &clap::Command,
        arg: Option<&clap::Arg>,
        value: &std::ffi::OsStr,
    ) -> Result<T, clap::Error> {
        let text = value.to_string_lossy();
        text.parse::<T>().map_err(|e| {
            let what = arg.map_or_else(String::new, |a| format!("{a}: "));
            clap::Error::raw(clap::error::ErrorKind::InvalidValue, format!("{what}{e}\n"))
        })
    }

    fn possible_values(&self) -> Option<Box<dyn Iterator<Item = PossibleValue> + '_>> {
        Some(Box::new(T::NAMES.iter().map(|name| PossibleValue::new(*name))))
    }
}

/// A clap parser for a whole number of at least `min`, which says so for a negative or a fractional value
/// (clap's own reads `-1` as an unknown flag and `1.5` as a bad digit).
pub fn whole<T>(min: u64) -> impl TypedValueParser<Value = T>
where
    T: TryFrom<u64> + Clone + Send + Sync + 'static,
{
    move |text: &str| -> Result<T, String> {
        let value: i128 = text.trim().parse().map_err(|_| format!("`{text}` is not a whole number"))?;
        if value < i128::from(min) {
            return Err(format!("{value} must be a whole number of at least {min}"));
        }
        u64::try_from(value)
            .ok()
            .and_then(|v| T::try_from(v).ok())
            .ok_or_else(|| format!("{value} is too large"))
    }
}
