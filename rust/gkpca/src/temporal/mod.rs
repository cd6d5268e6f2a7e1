//! Temporal filters for motion: every filter takes a frames × dims matrix and filters each
//! column (one coordinate over time) along the frames, in parallel over the columns.
//!
//! - [`butterworth`]: zero-lag Butterworth low-pass, the design of `scipy.signal.butter(order,
//!   cutoff, fs=fps, output="sos")` and the forward-backward filtering of
//!   `scipy.signal.sosfiltfilt` (odd padding, scipy's padlen, `sosfilt_zi` initial conditions).
//! - [`winter`]: the cutoff by Winter's residual analysis (`cutoff="auto"`).
//! - [`savgol`]: Savitzky–Golay smoothing, `scipy.signal.savgol_filter(..., mode="interp")`.
//! - [`gaussian`]: Gaussian smoothing, `scipy.ndimage.gaussian_filter1d` (mode "reflect",
//!   truncate 4).
//! - [`rts`]: a Rauch–Tung–Striebel smoother on a constant-velocity Kalman model.
//! - [`wiener`]: a multichannel Wiener smoother with a clean motion's lagged covariances
//!   (all coordinates together, not one column at a time).
//! - [`padding`]: the edge extensions and the column-parallel driver shared by them.
//!
//! Results do not depend on the thread count (each column is filtered on its own, always the
//! same way). Bad input (NaN, too few frames for the padding, a cutoff at or above Nyquist)
//! is an error naming the parameter, never a panic.
//!
//! # Example
//! ```
//! use ndarray::Array2;
//! use gkpca::temporal;
//! let x = Array2::from_shape_fn((200, 2), |(i, j)| (i as f64 * 0.05 + j as f64).sin());
//! let y = temporal::butterworth::filtfilt(x.view(), 120.0, 6.0, 2)?;
//! let z = temporal::savgol::savgol(x.view(), 11, 3)?;
//! let g = temporal::gaussian::gaussian(x.view(), 2.0)?;
//! assert_eq!(y.dim(), x.dim());
//! assert_eq!(z.dim(), x.dim());
//! assert_eq!(g.dim(), x.dim());
//! # Ok::<(), gkpca::GkpcaError>(())
//! ```

pub mod butterworth;
pub mod gaussian;
pub mod padding;
pub mod rts;
pub mod savgol;
pub mod wiener;
pub mod winter;

pub use butterworth::{butter_sos, filtfilt};
pub use gaussian::gaussian;
pub use rts::{RtsOptions, rts_smooth};
pub use savgol::savgol;
pub use wiener::{WienerFilter, WienerSmoother};
pub use winter::{WinterOptions, winter_cutoff};
