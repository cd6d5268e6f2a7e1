//! De-noise a pose matrix with a model saved from Python (`est.save(path)`) or from Rust
//! (`gkpca::Model::save`):
//!
//! ```text
//! cargo run --release -p gkpca --example denoise -- MODEL INPUT.npy OUTPUT.npy
//! ```
//!
//! INPUT.npy holds a 2-D float64 matrix (poses × values, as `np.save` writes it); OUTPUT.npy
//! receives the de-noised poses, written atomically. The settings (temporal `window`, the
//! pre-image — `preimage` "fixed-point", "learned" or "kwok-tsang", `preimage_lambda`,
//! `n_neighbors`, `init`, `max_iter`, `tol` — and `n_jobs`) are the ones stored in the model,
//! so the result equals Python's `gkpca.load(MODEL).denoise(np.load(INPUT))`. The input is
//! never overwritten.

use std::error::Error;
use std::path::Path;
use std::process::ExitCode;

use gkpca::{Model, npy};

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    if args.len() != 3 || args.iter().any(|a| a == "-h" || a == "--help") {
        eprintln!("usage: denoise MODEL INPUT.npy OUTPUT.npy");
        return ExitCode::from(2);
    }
    match run(
        Path::new(&args[0]),
        Path::new(&args[1]),
        Path::new(&args[2]),
    ) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("denoise: error: {e}");
            ExitCode::FAILURE
        }
    }
}

fn run(model: &Path, input: &Path, output: &Path) -> Result<(), Box<dyn Error>> {
    if same_file(input, output) {
        return Err(format!(
            "the output {} is the input file; choose another output path",
            output.display()
        )
        .into());
    }
    let model = Model::load(model)?;
    model.check_supported()?; // settings this crate does not know fail by name
    let x = npy::read(input)?;
    if x.ncols() != model.n_features() {
        return Err(format!(
            "{} has {} values per pose, the {} model expects {}",
            input.display(),
            x.ncols(),
            model.estimator(),
            model.n_features()
        )
        .into());
    }
    let out = model.denoise(x.view())?;
    npy::write(output, out.poses.view())?;
    let converged = out.converged.iter().filter(|&&c| c).count();
    let flagged = out.flagged.iter().filter(|&&f| f).count();
    eprintln!(
        "denoise: {} poses × {} values with {}: {converged} converged, {flagged} flagged -> {}",
        x.nrows(),
        x.ncols(),
        model.estimator(),
        output.display()
    );
    Ok(())
}

/// Whether `a` and `b` name the same existing file (through links or `..` too).
fn same_file(a: &Path, b: &Path) -> bool {
    let (Ok(ma), Ok(mb)) = (std::fs::metadata(a), std::fs::metadata(b)) else {
        return false;
    };
    #[cfg(unix)]
    {
        use std::os::unix::fs::MetadataExt;
        if ma.dev() == mb.dev() && ma.ino() == mb.ino() {
            return true;
        }
    }
    let _ = (ma, mb);
    matches!(
        (std::fs::canonicalize(a), std::fs::canonicalize(b)),
        (Ok(x), Ok(y)) if x == y
    )
}
