//! Fit a model in Rust and save it in the model file format Python's `gkpca.load` reads:
//!
//! ```text
//! cargo run --release -p gkpca --example fit -- KIND TRAIN.npy MODEL [OPTIONS]
//!   KIND: pca | kpca | greedy
//!   --n-components K   axes kept (default 8, at most what the data allow)
//!   --sigma S          Gaussian width (default 1.0)
//!   --fraction F       greedy: keep round(F·N) frames (default 0.3)
//!   --seed N           greedy: seed of the random selections (default 0)
//! ```
//!
//! TRAIN.npy holds a 2-D float64 matrix of training poses (poses × values).

use std::error::Error;
use std::process::ExitCode;

use gkpca::greedy::{GreedyKpca, GreedyOptions};
use gkpca::select::SelectOptions;
use gkpca::{EigenSolver, KernelPca, KernelSpec, KpcaOptions, Model, Pca, PreimageOptions, npy};

const USAGE: &str = "usage: fit {pca|kpca|greedy} TRAIN.npy MODEL [--n-components K] \
                     [--sigma S] [--fraction F] [--seed N]";

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    match run(&args) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("fit: error: {e}\n{USAGE}");
            ExitCode::FAILURE
        }
    }
}

fn run(args: &[String]) -> Result<(), Box<dyn Error>> {
    let mut positional = Vec::new();
    let (mut k, mut sigma, mut fraction, mut seed) = (8usize, 1.0f64, 0.3f64, 0u64);
    let mut it = args.iter();
    while let Some(a) = it.next() {
        let mut value = || it.next().ok_or_else(|| format!("{a} needs a value"));
        match a.as_str() {
            "--n-components" => k = value()?.parse()?,
            "--sigma" => sigma = value()?.parse()?,
            "--fraction" => fraction = value()?.parse()?,
            "--seed" => seed = value()?.parse()?,
            s if s.starts_with("--") => return Err(format!("unknown option {s}").into()),
            _ => positional.push(a.as_str()),
        }
    }
    let [kind, train, out] = positional[..] else {
        return Err("expected KIND TRAIN.npy MODEL".into());
    };
    let x = npy::read(train)?;
    let pre = PreimageOptions::default();
    let model = match kind {
        "pca" => Model::pca(Pca::fit(x.view(), k.min(x.nrows()).min(x.ncols()))?),
        "kpca" => {
            let opts = KpcaOptions {
                n_components: k.min(x.nrows()),
                eigen_solver: EigenSolver::Auto,
            };
            let m = KernelPca::fit(x.view(), KernelSpec::gaussian(sigma)?, opts)?;
            Model::kernel_pca(m, &opts, &pre)
        }
        "greedy" => {
            let opts = GreedyOptions {
                n_components: k,
                select: SelectOptions {
                    fraction: Some(fraction),
                    seed,
                    ..Default::default()
                },
                ..Default::default()
            };
            let m = GreedyKpca::fit(x.view(), KernelSpec::gaussian(sigma)?, opts)?;
            Model::greedy_kpca(m, &opts, &pre)
        }
        other => return Err(format!("unknown model kind {other:?}").into()),
    };
    model.save(out)?;
    eprintln!("fit: {} on {} poses -> {out}", model.estimator(), x.nrows());
    Ok(())
}
