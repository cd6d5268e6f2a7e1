//! The selection's settings, checked once where they enter: [`SelectOptions`] (plain fields, a
//! `Default`) becomes a [`ValidSelectOptions`] for a given number of frames through
//! [`SelectOptions::validate`], and the selection steps read only the validated type.
//! [`Selection`] is parsed from its name here and nowhere else.

use crate::error::{Result, invalid};

/// The selection rule.
///
/// # Example
/// ```
/// use gkpca::select::Selection;
/// assert_eq!(Selection::parse("lookahead", 4).unwrap(), Selection::Lookahead { steps: 4 });
/// assert!(Selection::parse("lookahead", 1).is_err());
/// assert!(Selection::parse("kmeans", 2).is_err());
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Selection {
    /// The seed's greedy rule: the frame with the largest residual (lowest index on ties).
    Greedy,
    /// Franc's `greedyappx` scoring: run `steps` greedy steps ahead, then pick the frame whose
    /// residual, restricted to the lookahead subspace, removes the most squared residual.
    Lookahead {
        /// Lookahead depth p ≥ 2 (p = 1 scores every frame equally).
        steps: usize,
    },
    /// Randomly pivoted Cholesky: the pivot is sampled with probability proportional to its
    /// residual (seeded).
    RpCholesky,
    /// A uniformly random subset (seeded), the baseline. Frames already in the span of the
    /// selected images (residual at most the rank tolerance) are skipped.
    Uniform,
}

impl Selection {
    /// Parses "greedy", "lookahead" (with depth `lookahead` ≥ 2), "rpcholesky" or "uniform".
    pub fn parse(name: &str, lookahead: usize) -> Result<Self> {
        match name {
            "greedy" => Ok(Selection::Greedy),
            "lookahead" => {
                check_depth(lookahead)?;
                Ok(Selection::Lookahead { steps: lookahead })
            }
            "rpcholesky" => Ok(Selection::RpCholesky),
            "uniform" => Ok(Selection::Uniform),
            other => Err(invalid(
                "selection",
                format!(
                    "unknown selection {other:?}; expected \"greedy\", \"lookahead\", \
                     \"rpcholesky\" or \"uniform\""
                ),
            )),
        }
    }

    /// The name [`Selection::parse`] accepts.
    ///
    /// # Example
    /// ```
    /// assert_eq!(gkpca::select::Selection::RpCholesky.name(), "rpcholesky");
    /// ```
    pub fn name(&self) -> &'static str {
        match self {
            Selection::Greedy => "greedy",
            Selection::Lookahead { .. } => "lookahead",
            Selection::RpCholesky => "rpcholesky",
            Selection::Uniform => "uniform",
        }
    }
}

fn check_depth(steps: usize) -> Result<()> {
    if steps < 2 {
        return Err(invalid(
            "lookahead",
            format!("the lookahead depth must be >= 2, got {steps}"),
        ));
    }
    Ok(())
}

/// How greedy selection ([`Selection::Greedy`]) is computed. Every choice gives bit-identical
/// indices, factor, residuals and curves; only the time differs. The other rules always run
/// step by step.
///
/// # Example
/// ```
/// use gkpca::select::{Blocking, SelectOptions, select};
/// use gkpca::KernelSpec;
/// use ndarray::Array2;
/// let x = Array2::from_shape_fn((300, 3), |(i, j)| ((i * (j + 5)) % 11) as f64 / 4.0);
/// let k = KernelSpec::gaussian(0.8).unwrap();
/// let opts = SelectOptions { n_basis: Some(40), ..Default::default() };
/// let a = select(x.view(), &k, &opts).unwrap();
/// let b = select(x.view(), &k, &SelectOptions { blocking: Blocking::Off, ..opts }).unwrap();
/// assert_eq!(a.indices, b.indices);
/// assert_eq!(a.factor, b.factor);
/// ```
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Blocking {
    /// Blocks of steps over the frames of largest residual, sized from N and M (the default):
    /// `max(N / 64, 512)` active rows, and as many steps per block as keep the catch-up's
    /// `N × s` buffer within 1/20 of the factor and 1 GiB (16 to 256, a multiple of 8).
    #[default]
    Auto,
    /// Step by step: the reference, which reads the whole factor at every step.
    Off,
    /// Blocks of at most `steps` steps over `active` rows (both ≥ 1); for tests and tuning.
    Sizes {
        /// Rows of largest residual a block works on.
        active: usize,
        /// Largest number of steps per block.
        steps: usize,
    },
}

/// Options of [`select`](super::select). Selection stops after the first step at which any
/// rule holds.
///
/// # Example
/// ```
/// use gkpca::select::{SelectOptions, Selection};
/// let o = SelectOptions { n_basis: Some(50), tol_mean: Some(1e-3), ..Default::default() };
/// assert_eq!(o.selection, Selection::Greedy);
/// assert_eq!(o.count_limit(1000).unwrap(), 50);
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SelectOptions {
    /// The selection rule.
    pub selection: Selection,
    /// At most this many frames (1 ≤ n_basis ≤ N). Takes precedence over `fraction`.
    pub n_basis: Option<usize>,
    /// At most `round(fraction · N)` frames (halves away from zero; at least 1), `0 < fraction ≤ 1`; used when
    /// `n_basis` is `None`. With neither, up to N frames.
    pub fraction: Option<f64>,
    /// Stop once the largest residual is at most this (≥ 0).
    pub tol_max: Option<f64>,
    /// Stop once the mean residual ε_MS (the seed's eqs. 7 and 9) is at most this (≥ 0).
    pub tol_mean: Option<f64>,
    /// Seed of the random variants.
    pub seed: u64,
    /// How greedy selection is computed (the results do not depend on it).
    pub blocking: Blocking,
}

impl Default for SelectOptions {
    /// Greedy, 30% of the frames (the seed's setting), no tolerances, seed 0, blocked.
    fn default() -> Self {
        SelectOptions {
            selection: Selection::Greedy,
            n_basis: None,
            fraction: Some(0.3),
            tol_max: None,
            tol_mean: None,
            seed: 0,
            blocking: Blocking::Auto,
        }
    }
}

/// [`SelectOptions`] checked for a number of frames by [`SelectOptions::validate`]: read the
/// options through `Deref`, the largest number of frames to select through
/// [`ValidSelectOptions::count_limit`].
///
/// # Example
/// ```
/// use gkpca::select::SelectOptions;
/// let v = SelectOptions { fraction: Some(0.5), ..Default::default() }.validate(9).unwrap();
/// assert_eq!((v.count_limit(), v.fraction), (5, Some(0.5)));
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ValidSelectOptions {
    opts: SelectOptions,
    count_limit: usize,
}

impl ValidSelectOptions {
    /// The largest number of frames to select (≥ 1).
    pub fn count_limit(&self) -> usize {
        self.count_limit
    }
}

impl std::ops::Deref for ValidSelectOptions {
    type Target = SelectOptions;
    fn deref(&self) -> &SelectOptions {
        &self.opts
    }
}

impl SelectOptions {
    /// Checks the options for `n` frames.
    ///
    /// # Errors
    /// `n_basis` outside `1..=n`, `fraction` outside (0, 1], negative or non-finite tolerances,
    /// a lookahead depth below 2, block sizes of 0, no frames (each an `InvalidParameter` naming the
    /// option).
    pub fn validate(&self, n: usize) -> Result<ValidSelectOptions> {
        if n == 0 {
            return Err(invalid("x", "there are no frames to select from"));
        }
        if let Selection::Lookahead { steps } = self.selection {
            check_depth(steps)?;
        }
        for (name, tol) in [("tol", self.tol_max), ("tol_mean", self.tol_mean)] {
            if let Some(t) = tol
                && !(t.is_finite() && t >= 0.0)
            {
                return Err(invalid(name, format!("must be finite and >= 0, got {t}")));
            }
        }
        if let Some(f) = self.fraction
            && !(f.is_finite() && f > 0.0 && f <= 1.0)
        {
            return Err(invalid("fraction", format!("must be in (0, 1], got {f}")));
        }
        if let Blocking::Sizes { active, steps } = self.blocking
            && (active < 1 || steps < 1)
        {
            return Err(invalid(
                "blocking",
                format!("block sizes must be >= 1, got {active} active rows and {steps} steps"),
            ));
        }
        let count_limit = match (self.n_basis, self.fraction) {
            (Some(m), _) if m < 1 || m > n => {
                return Err(invalid(
                    "n_basis",
                    format!("must be in 1..={n} (the number of frames), got {m}"),
                ));
            }
            (Some(m), _) => m,
            (None, Some(f)) => ((f * n as f64).round() as usize).clamp(1, n),
            (None, None) => n,
        };
        Ok(ValidSelectOptions {
            opts: *self,
            count_limit,
        })
    }

    /// Checks the options for `n` frames and returns the largest number of frames to select
    /// ([`SelectOptions::validate`]'s [`ValidSelectOptions::count_limit`]).
    ///
    /// # Errors
    /// As [`SelectOptions::validate`].
    ///
    /// # Example
    /// ```
    /// use gkpca::select::SelectOptions;
    /// let o = SelectOptions { fraction: Some(0.3), ..Default::default() };
    /// assert_eq!(o.count_limit(10).unwrap(), 3);
    /// let bad = SelectOptions { fraction: Some(1.5), ..Default::default() };
    /// assert!(bad.count_limit(10).unwrap_err().to_string().contains("fraction"));
    /// ```
    pub fn count_limit(&self, n: usize) -> Result<usize> {
        Ok(self.validate(n)?.count_limit)
    }
}
