//! Running work on a chosen number of threads without global side effects.

use std::sync::OnceLock;

use ndarray::{Array2, ArrayView2};

use crate::error::{GkpcaError, Result, invalid};

/// The process that first ran [`with_threads`] with `None` (and so may have started rayon's
/// global pool).
static GLOBAL_POOL_PID: OnceLock<u32> = OnceLock::new();

fn global_pool_usable() -> bool {
    let pid = std::process::id();
    *GLOBAL_POOL_PID.get_or_init(|| pid) == pid
}

/// The most threads a pool gets: the cores available to the process
/// (`std::thread::available_parallelism`).
///
/// # Example
/// ```
/// assert!(gkpca::parallel::max_threads() >= 1);
/// ```
pub fn max_threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// Runs `f` on a dedicated rayon pool of `n_jobs` threads, at most [`max_threads`] (`None`:
/// rayon's current pool; `Some(0)` is rejected). Every parallel loop of the engine inside `f` uses that pool, and the
/// engine's results do not depend on the number of threads. The dedicated pool ends with the
/// call: nothing global changes.
///
/// Safe after `fork`: in a child forked after the parent used rayon's global pool through this
/// function, `None` runs on a new pool of `available_parallelism` threads for the call (the
/// global pool's threads are not copied by `fork`).
///
/// # Example
/// ```
/// let n = gkpca::parallel::with_threads(Some(2), || rayon::current_num_threads()).unwrap();
/// assert_eq!(n, 2.min(gkpca::parallel::max_threads()));
/// // a million threads are not spawned: the pool has one per core
/// let n = gkpca::parallel::with_threads(Some(1 << 20), || rayon::current_num_threads()).unwrap();
/// assert_eq!(n, gkpca::parallel::max_threads());
/// ```
pub fn with_threads<T: Send>(n_jobs: Option<usize>, f: impl FnOnce() -> T + Send) -> Result<T> {
    match n_jobs {
        // In a process forked after rayon's global pool started, that pool's threads do not
        // exist (fork copies only the calling thread) and work sent to it would never run: such
        // a child gets a pool of its own for the call instead.
        None if rayon::current_thread_index().is_some() || global_pool_usable() => Ok(f()),
        None => with_threads(Some(max_threads()), f),
        Some(0) => Err(invalid("n_jobs", "must be >= 1 (or None for all cores)")),
        Some(n) => {
            // more threads than cores only costs memory and start-up (results do not depend on
            // the count), and a huge count would spawn threads until the system refuses
            let n = n.min(max_threads());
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

/// The rows of the parts one after the other (the results of parallel batches, in order).
pub(crate) fn concat<'a>(
    parts: impl Iterator<Item = ArrayView2<'a, f64>>,
    ncols: usize,
) -> Array2<f64> {
    let mut data = Vec::new();
    let mut rows = 0;
    for p in parts {
        rows += p.nrows();
        data.extend(p.iter());
    }
    Array2::from_shape_vec((rows, ncols), data).expect("consistent parts")
}
