//! When selection stops: [`StopReason`] and the stopping rules, applied after every step by
//! both the step-by-step and the blocked greedy selection.

use super::Selected;
use super::options::ValidSelectOptions;
use super::plain::Stats;
use crate::error::{Result, invalid};

/// Why selection stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum StopReason {
    /// `n_basis` (or `fraction · N`) frames were selected.
    Count,
    /// The largest residual reached `tol_max`.
    TolMax,
    /// The mean residual reached `tol_mean`.
    TolMean,
    /// No frame is left outside the span of the selected images.
    Exhausted,
}

impl StopReason {
    /// "count", "tol", "tol_mean" or "exhausted" (the option that stopped the selection).
    ///
    /// # Example
    /// ```
    /// use gkpca::select::StopReason;
    /// assert_eq!(StopReason::parse(StopReason::TolMean.name()).unwrap(), StopReason::TolMean);
    /// ```
    pub fn name(&self) -> &'static str {
        match self {
            StopReason::Count => "count",
            StopReason::TolMax => "tol",
            StopReason::TolMean => "tol_mean",
            StopReason::Exhausted => "exhausted",
        }
    }

    /// Parses a name given by [`StopReason::name`].
    pub fn parse(name: &str) -> Result<Self> {
        match name {
            "count" => Ok(StopReason::Count),
            "tol" => Ok(StopReason::TolMax),
            "tol_mean" => Ok(StopReason::TolMean),
            "exhausted" => Ok(StopReason::Exhausted),
            other => Err(invalid("stop", format!("unknown stop reason {other:?}"))),
        }
    }
}

/// The stopping rules of one selection over `n` frames.
#[derive(Debug, Clone, Copy)]
pub(super) struct Rules {
    /// The largest number of frames to select (≥ 1).
    pub(super) count: usize,
    tol_max: Option<f64>,
    tol_mean: Option<f64>,
    n: usize,
}

impl Rules {
    pub(super) fn new(opts: &ValidSelectOptions, n: usize) -> Rules {
        Rules {
            count: opts.count_limit(),
            tol_max: opts.tol_max,
            tol_mean: opts.tol_mean,
            n,
        }
    }

    /// Whether a largest residual `max` meets the `tol_max` rule.
    pub(super) fn max_met(&self, max: f64) -> bool {
        self.tol_max.is_some_and(|t| max <= t)
    }

    /// Appends the mean and largest residual after a step (`total`: the statistics of all
    /// rows; the step's pivot is already in `out.indices`) and returns the rule that stops the
    /// selection there, if any: the largest residual, the mean residual, the count, in that
    /// order.
    pub(super) fn after_step(&self, out: &mut Selected, total: Stats) -> Option<StopReason> {
        let mean = total.sum / self.n as f64;
        out.residual_mean.push(mean);
        out.residual_max.push(total.max);
        if self.max_met(total.max) {
            Some(StopReason::TolMax)
        } else if self.tol_mean.is_some_and(|t| mean <= t) {
            Some(StopReason::TolMean)
        } else if out.indices.len() == self.count {
            Some(StopReason::Count)
        } else {
            None
        }
    }
}
