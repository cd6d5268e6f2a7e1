//! Size guards before the engine's large allocations (N × N kernel matrices, d × d
//! covariances, dense eigen-solves, the learned pre-image's regression).
//!
//! [`check`] compares the bytes an allocation needs with the memory actually available: the
//! smaller of `MemAvailable` in `/proc/meminfo` and the head-room under the address-space
//! limit (`RLIMIT_AS`, read from `/proc/self/limits`, minus the current `VmSize`). Where
//! neither can be read (not Linux), only sizes beyond the address space are refused.
//! [`set_limit`] replaces the measured figure, for tests and for users who want a lower
//! ceiling; the engine reads no environment variable (the Python bindings set the limit from
//! `GKPCA_MEMORY_LIMIT` before every engine call).

use std::sync::atomic::{AtomicU64, Ordering};

use crate::error::{GkpcaError, Result};

/// Limit set by [`set_limit`] (0: none).
static LIMIT: AtomicU64 = AtomicU64::new(0);

/// Replaces the measured available memory by `bytes` for every later [`check`] in the process
/// (`None`: measure again). Meant for tests and for programs that want a lower ceiling (the
/// Python bindings pass `GKPCA_MEMORY_LIMIT` here).
///
/// # Example
/// ```
/// gkpca::memory::set_limit(Some(1 << 20));
/// assert!(gkpca::memory::check("x", "a test matrix", 1 << 30, "use less").is_err());
/// gkpca::memory::set_limit(None);
/// ```
pub fn set_limit(bytes: Option<u64>) {
    LIMIT.store(bytes.unwrap_or(0), Ordering::SeqCst);
}

fn read_kb(path: &str, key: &str) -> Option<u64> {
    let text = std::fs::read_to_string(path).ok()?;
    let line = text.lines().find(|l| l.starts_with(key))?;
    line[key.len()..]
        .split_whitespace()
        .next()?
        .parse::<u64>()
        .ok()
        .map(|kb| kb.saturating_mul(1024))
}

/// The soft address-space limit in bytes (`None`: unlimited or unknown).
fn address_space_limit() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/self/limits").ok()?;
    let line = text.lines().find(|l| l.starts_with("Max address space"))?;
    line["Max address space".len()..]
        .split_whitespace()
        .next()?
        .parse::<u64>()
        .ok()
}

/// The bytes the engine may still allocate, and where the figure comes from; `None` when it
/// cannot be told.
///
/// # Example
/// ```
/// if let Some((bytes, source)) = gkpca::memory::available() {
///     assert!(bytes > 0 || !source.is_empty());
/// }
/// ```
pub fn available() -> Option<(u64, &'static str)> {
    let set = LIMIT.load(Ordering::SeqCst);
    if set > 0 {
        return Some((set, "the limit set for the engine"));
    }
    let mem = read_kb("/proc/meminfo", "MemAvailable:").map(|b| (b, "MemAvailable"));
    let aspace = address_space_limit().map(|lim| {
        let used = read_kb("/proc/self/status", "VmSize:").unwrap_or(0);
        (
            lim.saturating_sub(used),
            "the address-space limit (ulimit -v)",
        )
    });
    match (mem, aspace) {
        (Some(a), Some(b)) => Some(if b.0 < a.0 { b } else { a }),
        (a, b) => a.or(b),
    }
}

/// Refuses an allocation of `bytes` for `what` when it exceeds the available memory (see the
/// module documentation), as an [`GkpcaError::InvalidParameter`] on `name` whose message gives
/// both sizes and `hint` (what to do instead).
///
/// # Example
/// ```
/// assert!(gkpca::memory::check("x", "a tiny matrix", 64, "").is_ok());
/// let err = gkpca::memory::check("x", "a huge matrix", u128::MAX, "use less").unwrap_err();
/// assert!(err.to_string().contains("use less"));
/// ```
pub fn check(name: &'static str, what: &str, bytes: u128, hint: &str) -> Result<()> {
    let gb = |b: f64| b / 1e9;
    let refuse = |avail: u128, source: &str| GkpcaError::InvalidParameter {
        name,
        reason: format!(
            "{what} needs {:.2} GB, more than the {:.2} GB available ({source}); {hint}",
            gb(bytes as f64),
            gb(avail as f64)
        ),
    };
    let space = isize::MAX as u128;
    if bytes > space {
        return Err(refuse(space, "the address space"));
    }
    match available() {
        Some((avail, source)) if bytes > u128::from(avail) => {
            Err(refuse(u128::from(avail), source))
        }
        _ => Ok(()),
    }
}

/// Bytes of `count` f64 values times `copies` (saturating, for [`check`]).
pub(crate) fn f64s(rows: usize, cols: usize, copies: f64) -> u128 {
    ((rows as f64) * (cols as f64) * 8.0 * copies) as u128
}

/// Hint for N × N allocations of kernel PCA.
pub(crate) const KPCA_HINT: &str = "use greedy kernel PCA (GreedyKernelPCADenoiser, `--method \
     gkpca`) with a smaller basis (n_basis or fraction), or fewer training frames";
