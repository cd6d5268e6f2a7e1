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

impl ValidSelectOptions {
    /// The rule that stops the selection after a step (the `steps`-th), given the largest
    /// and the mean residual of all frames after it: the largest residual (`tol_max`), the
    /// mean residual (`tol_mean`), the count, in that order; `None` to go on. Every path of
    /// [`select`](super::select) stops here, and so does a driver of the distributed
    /// [`shard`](super::shard)s (Python's `distributed.py`).
    ///
    /// # Example
    /// ```
    /// use gkpca::select::{SelectOptions, StopReason};
    /// let v = SelectOptions { n_basis: Some(3), tol_max: Some(0.1), ..Default::default() }
    ///     .validate(10)
    ///     .unwrap();
    /// assert_eq!(v.stop_after(1, 0.5, 0.2), None);
    /// assert_eq!(v.stop_after(2, 0.05, 0.01), Some(StopReason::TolMax));
    /// assert_eq!(v.stop_after(3, 0.5, 0.2), Some(StopReason::Count));
    /// ```
    pub fn stop_after(&self, steps: usize, max: f64, mean: f64) -> Option<StopReason> {
        if self.tol_max.is_some_and(|t| max <= t) {
            Some(StopReason::TolMax)
        } else if self.tol_mean.is_some_and(|t| mean <= t) {
            Some(StopReason::TolMean)
        } else if steps >= self.count_limit() {
            Some(StopReason::Count)
        } else {
            None
        }
    }
}

/// The stopping rules of one selection over `n` frames.
#[derive(Debug, Clone, Copy)]
pub(super) struct Rules {
    opts: ValidSelectOptions,
    /// The largest number of frames to select (≥ 1).
    pub(super) count: usize,
    n: usize,
}

impl Rules {
    pub(super) fn new(opts: &ValidSelectOptions, n: usize) -> Rules {
        Rules {
            opts: *opts,
            count: opts.count_limit(),
            n,
        }
    }

    /// Whether a largest residual `max` meets the `tol_max` rule.
    pub(super) fn max_met(&self, max: f64) -> bool {
        self.opts.tol_max.is_some_and(|t| max <= t)
    }

    /// Appends the mean and largest residual after a step (`total`: the statistics of all
    /// rows; the step's pivot is already in `out.indices`) and returns the rule that stops the
    /// selection there ([`ValidSelectOptions::stop_after`]), if any.
    pub(super) fn after_step(&self, out: &mut Selected, total: Stats) -> Option<StopReason> {
        let mean = total.sum / self.n as f64;
        out.residual_mean.push(mean);
        out.residual_max.push(total.max);
        self.opts.stop_after(out.indices.len(), total.max, mean)
    }
}
