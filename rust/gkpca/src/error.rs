//! The engine's error type.
//!
//! Every fallible public function returns [`Result<T>`]. Bad input never panics: it becomes a
//! [`GkpcaError`] that says what was wrong and where (parameter name, shape, row and column).

use thiserror::Error;

/// Errors raised by the gkpca engine.
///
/// # Example
/// ```
/// use gkpca::{GkpcaError, KernelSpec};
/// let err = KernelSpec::gaussian(-1.0).unwrap_err();
/// assert!(matches!(err, GkpcaError::InvalidParameter { name: "sigma", .. }));
/// assert!(err.to_string().contains("sigma"));
/// ```
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum GkpcaError {
    /// A parameter is outside its allowed range.
    #[error("invalid parameter `{name}`: {reason}")]
    InvalidParameter {
        /// The parameter's name, as the user spells it.
        name: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// An array has the wrong shape.
    #[error("shape mismatch for `{what}`: expected {expected}, got {got}")]
    ShapeMismatch {
        /// Which array.
        what: &'static str,
        /// The expected shape, in words.
        expected: String,
        /// The shape that was passed.
        got: String,
    },
    /// An array holds NaN or infinity.
    #[error("`{what}` contains a non-finite value ({value}) at row {row}, column {col}")]
    NonFinite {
        /// Which array.
        what: &'static str,
        /// Row of the first offending value.
        row: usize,
        /// Column of the first offending value.
        col: usize,
        /// The offending value.
        value: f64,
    },
    /// An array is empty where data is required.
    #[error("`{what}` is empty: {reason}")]
    Empty {
        /// Which array.
        what: &'static str,
        /// Why data is required.
        reason: String,
    },
    /// The requested operation is not defined for this kernel.
    #[error("{operation} is not supported for the {kernel} kernel")]
    Unsupported {
        /// What was asked.
        operation: &'static str,
        /// The kernel's name.
        kernel: &'static str,
    },
    /// A numerical step failed (for example the eigensolver did not converge).
    #[error("numerical failure in {stage}: {reason}")]
    Numerical {
        /// Where it failed.
        stage: &'static str,
        /// What happened.
        reason: String,
    },
    /// A model file is malformed, truncated, tampered with or of a future version.
    #[error("model file error: {0}")]
    Format(String),
    /// An I/O error, with the path involved.
    #[error("I/O error on {path}: {reason}")]
    Io {
        /// The file.
        path: String,
        /// The operating system's message.
        reason: String,
    },
}

impl GkpcaError {
    /// Whether the error is caused by the caller's input (shape, values, parameters), as opposed
    /// to a numerical or I/O failure. Bindings map these to `ValueError`.
    ///
    /// # Example
    /// ```
    /// use gkpca::GkpcaError;
    /// let e = GkpcaError::Empty { what: "x", reason: "no rows".into() };
    /// assert!(e.is_input_error());
    /// ```
    pub fn is_input_error(&self) -> bool {
        matches!(
            self,
            GkpcaError::InvalidParameter { .. }
                | GkpcaError::ShapeMismatch { .. }
                | GkpcaError::NonFinite { .. }
                | GkpcaError::Empty { .. }
                | GkpcaError::Unsupported { .. }
                | GkpcaError::Format(_)
        )
    }
}

/// The engine's result type.
pub type Result<T> = std::result::Result<T, GkpcaError>;

/// Builds an [`GkpcaError::InvalidParameter`].
pub(crate) fn invalid(name: &'static str, reason: impl Into<String>) -> GkpcaError {
    GkpcaError::InvalidParameter {
        name,
        reason: reason.into(),
    }
}
