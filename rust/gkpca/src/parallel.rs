//! Running work on a chosen number of threads without global side effects.

use crate::error::{GkpcaError, Result, invalid};

/// Runs `f` on a dedicated rayon pool of `n_jobs` threads (`None`: rayon's current pool;
/// `Some(0)` is rejected). Every parallel loop of the engine inside `f` uses that pool, and the
/// engine's results do not depend on the number of threads.
///
/// # Example
/// ```
/// let n = gkpca::parallel::with_threads(Some(2), || rayon::current_num_threads()).unwrap();
/// assert_eq!(n, 2);
/// ```
pub fn with_threads<T: Send>(n_jobs: Option<usize>, f: impl FnOnce() -> T + Send) -> Result<T> {
    match n_jobs {
        None => Ok(f()),
        Some(0) => Err(invalid("n_jobs", "must be >= 1 (or None for all cores)")),
        Some(n) => {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(n)
                .build()
                .map_err(|e| GkpcaError::Numerical {
                    stage: "thread pool",
                    reason: e.to_string(),
                })?;
            Ok(pool.install(f))
        }
    }
}
