//! Size guards before the engine's large allocations, with a small fake limit (one test: the
//! limit is global to this test binary).

use gkpca::greedy::{GreedyKpca, GreedyOptions};
use gkpca::preimage::{LearnedOptions, LearnedPreimage};
use gkpca::{EigenSolver, GkpcaError, KernelPca, KernelSpec, KpcaOptions, Pca};
use ndarray::Array2;

fn data(n: usize, d: usize) -> Array2<f64> {
    Array2::from_shape_fn((n, d), |(i, j)| ((i * 31 + j * 17) % 97) as f64 / 13.0)
}

fn refused(r: gkpca::Result<impl std::fmt::Debug>, words: &[&str]) {
    match r {
        Err(GkpcaError::InvalidParameter { reason, .. }) => {
            for w in words {
                assert!(reason.contains(w), "{w:?} not in {reason:?}");
            }
        }
        other => panic!("expected a size refusal, got {other:?}"),
    }
}

#[test]
fn every_square_allocation_is_checked_against_the_limit() {
    let x = data(300, 6);
    let opts = KpcaOptions {
        n_components: 4,
        eigen_solver: EigenSolver::Dense,
    };
    let gauss = KernelSpec::gaussian(2.0).unwrap();
    let fitted = KernelPca::fit(x.view(), gauss, opts).unwrap();
    // 300 x 300 x 8 bytes = 0.72 MB; with a limit of 0.5 MB every N x N step is refused
    gkpca::memory::set_limit(Some(500_000));
    refused(
        KernelPca::fit(x.view(), gauss, opts),
        &["GreedyKernelPCADenoiser", "300 x 300"],
    );
    refused(gkpca::kernel::gram(&gauss, x.view()), &["300 x 300"]);
    let wide = data(300, 400);
    refused(Pca::fit(wide.view(), 2), &["300 x 300 Gram"]);
    let tall = data(400, 300);
    refused(Pca::fit(tall.view(), 2), &["300 x 300 covariance"]);
    let g = GreedyOptions {
        n_components: 3,
        select: gkpca::select::SelectOptions {
            n_basis: Some(300),
            tol_max: Some(0.0),
            ..Default::default()
        },
        ..Default::default()
    };
    // a narrow kernel: every frame is selected, the basis is 300 frames
    let narrow = KernelSpec::gaussian(0.05).unwrap();
    let distinct = Array2::from_shape_fn((300, 6), |(i, j)| {
        ((i * (j + 3)) as f64 * 0.37).sin() + i as f64 * 1e-3
    });
    let r = GreedyKpca::fit(distinct.view(), narrow, g);
    assert!(r.is_err(), "greedy with a 300-frame basis under 0.5 MB");
    refused(
        LearnedPreimage::fit(&fitted, &LearnedOptions::default().validate().unwrap()),
        &["learned pre-image", "300 x 300"],
    );
    // small problems still run under the limit
    assert!(Pca::fit(data(40, 6).view(), 2).is_ok());
    gkpca::memory::set_limit(None);
    assert!(KernelPca::fit(x.view(), gauss, opts).is_ok());
}
