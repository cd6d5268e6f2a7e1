//! The pre-image's settings, checked once where they enter: [`PreimageOptions`] (plain fields,
//! a `Default`) becomes a [`Valid`] `PreimageOptions` through [`PreimageOptions::validate`],
//! and every pre-image takes the validated type, so none checks again. [`Method`] and
//! [`Start`] are parsed from their names here and nowhere else.

use crate::error::{Result, invalid};

/// Options that passed their `validate` (see the module documentation): read them through
/// `Deref`; the only way to make one is the options type's `validate`.
///
/// # Example
/// ```
/// let v = gkpca::PreimageOptions { max_iter: 20, ..Default::default() }.validate().unwrap();
/// assert_eq!(v.max_iter, 20);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Valid<T>(T);

impl<T> Valid<T> {
    /// Wraps options the caller has just checked (crate-internal: `validate` is the way in).
    pub(crate) fn checked(value: T) -> Self {
        Valid(value)
    }
    /// The options themselves.
    pub fn into_inner(self) -> T {
        self.0
    }
}

impl<T> std::ops::Deref for Valid<T> {
    type Target = T;
    fn deref(&self) -> &T {
        &self.0
    }
}

/// The pre-image method (Python's `preimage`).
///
/// # Example
/// ```
/// use gkpca::preimage::Method;
/// assert_eq!(Method::parse("kwok-tsang").unwrap(), Method::KwokTsang);
/// assert_eq!(Method::FixedPoint.name(), "fixed-point");
/// assert!(Method::parse("spline").unwrap_err().to_string().contains("preimage"));
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Method {
    /// The fixed point of Mika et al. (1999), with the penalty λ of Abrahamsen & Hansen
    /// (2011) ([`crate::preimage::fixed_point`]).
    #[default]
    FixedPoint,
    /// The distance-based pre-image of Kwok & Tsang (2004) ([`crate::preimage::kwok_tsang`]).
    KwokTsang,
    /// The learned (kernel ridge regression) pre-image ([`crate::preimage::learned`]).
    Learned,
}

impl Method {
    /// Every method, in the order of the documentation.
    pub const ALL: [Method; 3] = [Method::FixedPoint, Method::Learned, Method::KwokTsang];

    /// The method's name: "fixed-point", "learned" or "kwok-tsang".
    pub fn name(self) -> &'static str {
        match self {
            Method::FixedPoint => "fixed-point",
            Method::KwokTsang => "kwok-tsang",
            Method::Learned => "learned",
        }
    }

    /// Parses a method's [name](Method::name).
    ///
    /// # Errors
    /// An unknown name (an `InvalidParameter` naming `preimage`).
    pub fn parse(name: &str) -> Result<Self> {
        Method::ALL
            .into_iter()
            .find(|m| m.name() == name)
            .ok_or_else(|| {
                invalid(
                    "preimage",
                    format!(
                        "unknown pre-image {name:?}; expected \"fixed-point\", \"learned\" or \
                         \"kwok-tsang\""
                    ),
                )
            })
    }
}

/// Where the fixed-point iteration starts (Python's `init`).
///
/// # Example
/// ```
/// use gkpca::preimage::Start;
/// assert_eq!(Start::parse("kwok-tsang").unwrap(), Start::KwokTsang);
/// assert!(Start::parse("random").is_err());
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Start {
    /// The noisy pose itself (the default).
    #[default]
    Input,
    /// The basis (training) pose nearest to the noisy pose, in input space.
    Nearest,
    /// The Kwok–Tsang pre-image.
    KwokTsang,
}

impl Start {
    /// Every start, in the order of the documentation.
    pub const ALL: [Start; 3] = [Start::Input, Start::Nearest, Start::KwokTsang];

    /// The start's name: "input", "nearest" or "kwok-tsang".
    pub fn name(self) -> &'static str {
        match self {
            Start::Input => "input",
            Start::Nearest => "nearest",
            Start::KwokTsang => "kwok-tsang",
        }
    }

    /// Parses a start's [name](Start::name).
    ///
    /// # Errors
    /// An unknown name (an `InvalidParameter` naming `init`).
    pub fn parse(name: &str) -> Result<Self> {
        Start::ALL
            .into_iter()
            .find(|s| s.name() == name)
            .ok_or_else(|| {
                invalid(
                    "init",
                    format!(
                        "unknown start {name:?}; expected \"input\", \"nearest\" or \"kwok-tsang\""
                    ),
                )
            })
    }
}

/// Settings of every pre-image: the fixed point's `max_iter`, `tol`, `init` and `lambda`, the
/// Kwok–Tsang `n_neighbors` (also of the Kwok–Tsang start), and the number of axes. A method
/// reads the fields it uses.
///
/// # Example
/// ```
/// let o = gkpca::PreimageOptions { max_iter: 50, ..Default::default() };
/// assert!(o.validate().is_ok());
/// assert!(gkpca::PreimageOptions { lambda: -1.0, ..o }.validate().is_err());
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PreimageOptions {
    /// Iteration cap (≥ 1).
    pub max_iter: usize,
    /// Stop when the step `|z_{t+1} - z_t|` is at most `tol · s`, where `s` is the root mean
    /// squared distance of the basis poses to their mean (so `tol` is scale-free).
    pub tol: f64,
    /// Start of the iteration.
    pub init: Start,
    /// Weight λ ≥ 0 of the penalty `λ |z - x|²` (in the units of `1 / |x|²`; the update weighs
    /// the noisy pose by `λσ²` against `Σ γ_i k(z, b_i)`); 0 is the seed's fixed point.
    pub lambda: f64,
    /// Neighbours of the Kwok–Tsang pre-image and start (≥ 1; at most the number of basis
    /// frames are used).
    pub n_neighbors: usize,
    /// Number of principal axes used (`None`: all kept at fit).
    pub n_components: Option<usize>,
}

impl Default for PreimageOptions {
    fn default() -> Self {
        PreimageOptions {
            max_iter: 500,
            tol: 1e-7,
            init: Start::Input,
            lambda: 0.0,
            n_neighbors: 10,
            n_components: None,
        }
    }
}

impl PreimageOptions {
    /// Checks `max_iter ≥ 1`, `tol ≥ 0` and `λ ≥ 0` (finite) and `n_neighbors ≥ 1`.
    ///
    /// # Errors
    /// An `InvalidParameter` naming the first field out of range.
    pub fn validate(&self) -> Result<Valid<PreimageOptions>> {
        if self.max_iter < 1 {
            return Err(invalid("max_iter", "must be >= 1"));
        }
        if !(self.tol.is_finite() && self.tol >= 0.0) {
            return Err(invalid(
                "tol",
                format!("must be finite and >= 0, got {}", self.tol),
            ));
        }
        if !(self.lambda.is_finite() && self.lambda >= 0.0) {
            return Err(invalid(
                "lambda",
                format!("must be finite and >= 0, got {}", self.lambda),
            ));
        }
        if self.n_neighbors < 1 {
            return Err(invalid("n_neighbors", "must be >= 1, got 0"));
        }
        Ok(Valid(*self))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bad_options_are_input_errors_naming_the_field() {
        let d = PreimageOptions::default();
        for (o, name) in [
            (PreimageOptions { max_iter: 0, ..d }, "max_iter"),
            (PreimageOptions { tol: -1.0, ..d }, "tol"),
            (
                PreimageOptions {
                    lambda: f64::NAN,
                    ..d
                },
                "lambda",
            ),
            (
                PreimageOptions {
                    n_neighbors: 0,
                    ..d
                },
                "n_neighbors",
            ),
        ] {
            let e = o.validate().unwrap_err();
            assert!(e.is_input_error() && e.to_string().contains(name), "{e}");
        }
        assert_eq!(*d.validate().unwrap(), d);
    }

    #[test]
    fn names_parse_back_to_their_value() {
        for m in Method::ALL {
            assert_eq!(Method::parse(m.name()).unwrap(), m);
        }
        for s in Start::ALL {
            assert_eq!(Start::parse(s.name()).unwrap(), s);
        }
        assert!(Start::parse("Input").is_err());
    }
}
