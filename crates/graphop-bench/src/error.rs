//! The benchmark's one error type.
//!
//! Every failure of a lower crate is kept as the source of a [`BenchError`]; [`ResultExt`]
//! adds what the benchmark was doing (the file, the cell, the field) around it, so the
//! message reads as a chain from the outermost step to the root cause.

/// Errors of the benchmark crate.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// A step of the benchmark failed; `source` says why.
    #[error("{context}")]
    Context {
        /// What was being done (names the file, cell or field).
        context: String,
        /// The underlying failure.
        #[source]
        source: Box<BenchError>,
    },
    /// An inconsistent profile, argument, cache or result (the message names the field or
    /// file).
    #[error("{0}")]
    Invalid(String),
    /// Input or output failed.
    #[error(transparent)]
    Io(#[from] std::io::Error),
    /// Text could not be formatted.
    #[error(transparent)]
    Fmt(#[from] std::fmt::Error),
    /// A number could not be parsed.
    #[error(transparent)]
    ParseInt(#[from] std::num::ParseIntError),
    /// A number could not be parsed.
    #[error(transparent)]
    ParseFloat(#[from] std::num::ParseFloatError),
    /// A count does not fit its type.
    #[error(transparent)]
    IntRange(#[from] std::num::TryFromIntError),
    /// A TOML profile could not be parsed.
    #[error(transparent)]
    Toml(#[from] toml::de::Error),
    /// A JSON file could not be read or written.
    #[error(transparent)]
    Json(#[from] serde_json::Error),
    /// The splits, datasets or metrics failed.
    #[error(transparent)]
    Splits(#[from] graphop_splits::SplitsError),
    /// The simulator failed.
    #[error(transparent)]
    Sim(#[from] graphop_sim::SimError),
    /// A world model failed.
    #[error(transparent)]
    Wm(#[from] graphop_wm::WmError),
    /// A tensor operation failed.
    #[error(transparent)]
    Tensor(#[from] graphop_tensor::TensorError),
    /// Planning failed.
    #[error(transparent)]
    Plan(#[from] graphop_plan::PlanError),
    /// A morphology graph could not be built, or a batch could not be packed.
    #[error(transparent)]
    Morph(#[from] graphop_morph::MorphError),
    /// A figure's SVG could not be parsed for rendering.
    #[error(transparent)]
    Svg(#[from] resvg::usvg::Error),
    /// A figure's SVG is not well-formed XML.
    #[error(transparent)]
    Xml(#[from] roxmltree::Error),
}

impl BenchError {
    /// The whole chain of messages, outermost first, joined by `: ` (what `anyhow` prints
    /// with `{:#}`).
    pub fn chain(&self) -> String {
        let mut text = self.to_string();
        let mut source = std::error::Error::source(self);
        while let Some(e) = source {
            text.push_str(": ");
            text.push_str(&e.to_string());
            source = e.source();
        }
        text
    }
}

/// The benchmark's result type.
pub type Result<T, E = BenchError> = std::result::Result<T, E>;

/// Adds what the benchmark was doing to an error, keeping the error as the source.
pub trait ResultExt<T> {
    /// Wraps the error in `context`.
    fn context(self, context: impl Into<String>) -> Result<T>;
    /// Wraps the error in the context `f` builds (only on error).
    fn with_context<S: Into<String>>(self, f: impl FnOnce() -> S) -> Result<T>;
}

impl<T, E: Into<BenchError>> ResultExt<T> for std::result::Result<T, E> {
    fn context(self, context: impl Into<String>) -> Result<T> {
        self.map_err(|e| BenchError::Context {
            context: context.into(),
            source: Box::new(e.into()),
        })
    }

    fn with_context<S: Into<String>>(self, f: impl FnOnce() -> S) -> Result<T> {
        self.map_err(|e| BenchError::Context {
            context: f().into(),
            source: Box::new(e.into()),
        })
    }
}

impl<T> ResultExt<T> for Option<T> {
    fn context(self, context: impl Into<String>) -> Result<T> {
        self.ok_or_else(|| BenchError::Invalid(context.into()))
    }

    fn with_context<S: Into<String>>(self, f: impl FnOnce() -> S) -> Result<T> {
        self.ok_or_else(|| BenchError::Invalid(f().into()))
    }
}

/// Returns early with a [`BenchError::Invalid`] built from a format string.
macro_rules! bail {
    ($($arg:tt)*) => {
        return Err($crate::error::BenchError::Invalid(format!($($arg)*)))
    };
}

/// Returns early with a [`BenchError::Invalid`] unless the condition holds.
macro_rules! ensure {
    ($cond:expr, $($arg:tt)*) => {
        {
            let holds: bool = $cond;
            if !holds {
                $crate::error::bail!($($arg)*);
            }
        }
    };
}

/// A [`BenchError::Invalid`] built from a format string.
macro_rules! invalid {
    ($($arg:tt)*) => {
        $crate::error::BenchError::Invalid(format!($($arg)*))
    };
}

pub(crate) use {bail, ensure, invalid};

#[cfg(test)]
mod tests {
    use super::*;
    use std::error::Error as _;

    #[test]
    fn context_keeps_the_source_error() {
        let io: std::result::Result<(), std::io::Error> =
            Err(std::io::Error::new(std::io::ErrorKind::NotFound, "gone"));
        let err = io.context("reading data/x.toml").unwrap_err();
        assert_eq!(err.to_string(), "reading data/x.toml");
        assert_eq!(err.chain(), "reading data/x.toml: gone");
        let source = err.source().expect("the io error is kept");
        assert_eq!(source.to_string(), "gone");
    }

    #[test]
    fn missing_option_names_what_was_missing() {
        let err = None::<u8>.context("no seed 3 in the profile").unwrap_err();
        assert!(matches!(err, BenchError::Invalid(m) if m == "no seed 3 in the profile"));
    }
}
