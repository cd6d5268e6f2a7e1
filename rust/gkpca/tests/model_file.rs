//! Model files: every kind of model fitted here, saved, loaded and compared; damaged files
//! (truncated, tampered with, of a future version, inconsistent) must fail with a clear error
//! and never panic.

use std::path::PathBuf;

use gkpca::greedy::{Basis, GreedyKpca, GreedyOptions};
use gkpca::model::{FORMAT_VERSION, JsonValue, PREFIX_LEN, crc32, header_offset};
use gkpca::select::{SelectOptions, Selection};
use gkpca::{
    EigenSolver, GkpcaError, KernelPca, KernelSpec, KpcaOptions, Model, Pca, PreimageOptions,
    Start, npy, preimage,
};
use ndarray::Array2;

/// Deterministic pseudo-random data on a noisy closed curve (poses × 5 values).
fn poses(n: usize, seed: u64, noise: f64) -> Array2<f64> {
    let mut s = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    let mut rnd = move || {
        s ^= s << 13;
        s ^= s >> 7;
        s ^= s << 17;
        (s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    };
    Array2::from_shape_fn((n, 5), |(i, j)| {
        let t = i as f64 / n as f64 * std::f64::consts::TAU;
        let clean = match j {
            0 => t.cos(),
            1 => t.sin(),
            2 => (2.0 * t).cos(),
            3 => 0.5 * (3.0 * t).sin(),
            _ => 0.2 * t.cos() * t.sin(),
        };
        clean + noise * rnd()
    })
}

struct TempDir(PathBuf);

impl TempDir {
    fn new(tag: &str) -> Self {
        let p = std::env::temp_dir().join(format!("gkpca-model-test-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).unwrap();
        TempDir(p)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Fits one model of every kind (and variants of the stored settings); each comes with the
/// pre-image options it stores, for the reference de-noising.
fn models() -> Vec<(&'static str, Model)> {
    let x = poses(160, 1, 0.02);
    let kopts = KpcaOptions {
        n_components: 6,
        eigen_solver: EigenSolver::Dense,
    };
    let gauss = KernelSpec::gaussian(0.9).unwrap();
    let near = PreimageOptions {
        max_iter: 40,
        tol: 1e-5,
        init: Start::Nearest,
        ..Default::default()
    };
    let gopts = |basis, selection, seed| GreedyOptions {
        n_components: 5,
        basis,
        select: SelectOptions {
            selection,
            fraction: Some(0.25),
            seed,
            ..Default::default()
        },
        eigen_solver: EigenSolver::Auto,
    };
    let g1 = gopts(Basis::Subset, Selection::Greedy, 0);
    let g2 = gopts(Basis::Nystrom, Selection::RpCholesky, 7);
    let mut with_jobs = Model::kernel_pca(
        KernelPca::fit(x.view(), gauss, kopts).unwrap(),
        &kopts,
        &PreimageOptions::default(),
    );
    with_jobs.params_mut().set("n_jobs", 2);
    vec![
        ("pca", Model::pca(Pca::fit(x.view(), 3).unwrap())),
        (
            "kpca",
            Model::kernel_pca(
                KernelPca::fit(x.view(), gauss, kopts).unwrap(),
                &kopts,
                &PreimageOptions::default(),
            ),
        ),
        ("kpca_jobs", with_jobs),
        (
            "kpca_nearest",
            Model::kernel_pca(
                KernelPca::fit(x.view(), gauss, kopts).unwrap(),
                &kopts,
                &near,
            ),
        ),
        (
            "kpca_linear",
            Model::kernel_pca(
                KernelPca::fit(x.view(), KernelSpec::Linear, kopts).unwrap(),
                &kopts,
                &PreimageOptions::default(),
            ),
        ),
        (
            "greedy_subset",
            Model::greedy_kpca(GreedyKpca::fit(x.view(), gauss, g1).unwrap(), &g1, &near),
        ),
        (
            "greedy_nystrom",
            Model::greedy_kpca(
                GreedyKpca::fit(x.view(), gauss, g2).unwrap(),
                &g2,
                &PreimageOptions::default(),
            ),
        ),
    ]
}

/// The engine call the model stands for, made directly (not through `Model`).
fn reference_denoise(m: &Model, x: &Array2<f64>) -> Array2<f64> {
    let opts = m.preimage_options().unwrap();
    let fp = |model: &dyn gkpca::Projector| {
        preimage::fixed_point::denoise(model, x.view(), &opts, None)
            .unwrap()
            .poses
    };
    match m {
        Model::Pca { model, .. } => model.denoise(x.view()).unwrap(),
        Model::KernelPca { model, .. } => fp(model),
        Model::GreedyKpca { model, .. } => fp(model),
        _ => unreachable!("a new model kind needs a reference here"),
    }
}

fn same_parts(a: &Model, b: &Model) {
    assert_eq!(a.estimator(), b.estimator());
    assert_eq!(a.params(), b.params());
    match (a, b) {
        (Model::Pca { model: p, .. }, Model::Pca { model: q, .. }) => {
            assert_eq!(p.mean(), q.mean());
            assert_eq!(p.components(), q.components());
            assert_eq!(p.explained_variance(), q.explained_variance());
        }
        (Model::KernelPca { model: p, .. }, Model::KernelPca { model: q, .. }) => {
            assert_eq!(p.kernel(), q.kernel());
            assert_eq!(p.x_train(), q.x_train());
            assert_eq!(p.alpha(), q.alpha());
            assert_eq!(p.eigenvalues(), q.eigenvalues());
            assert_eq!(p.col_mean(), q.col_mean());
            assert_eq!(p.k_mean().to_bits(), q.k_mean().to_bits());
        }
        (
            Model::GreedyKpca {
                model: p, seed: s, ..
            },
            Model::GreedyKpca {
                model: q, seed: t, ..
            },
        ) => {
            assert_eq!(s, t);
            assert_eq!(p.kernel(), q.kernel());
            assert_eq!(p.basis_kind(), q.basis_kind());
            assert_eq!(p.basis_x(), q.basis_x());
            assert_eq!(p.alpha(), q.alpha());
            assert_eq!(p.eigenvalues(), q.eigenvalues());
            assert_eq!(p.mean_coef(), q.mean_coef());
            assert_eq!(p.selection(), q.selection());
        }
        _ => panic!("kinds differ"),
    }
}

#[test]
fn every_kind_round_trips_through_a_file() {
    let dir = TempDir::new("roundtrip");
    let noisy = poses(90, 2, 0.15);
    for (name, m) in models() {
        let path = dir.0.join(format!("{name}.gkpca"));
        m.save(&path).unwrap();
        let back = Model::load(&path).unwrap();
        same_parts(&m, &back);
        let want = reference_denoise(&m, &noisy);
        let got = back.denoise(noisy.view()).unwrap();
        assert_eq!(got.poses, want, "{name}: de-noising differs after loading");
        let again = m.denoise(noisy.view()).unwrap();
        assert_eq!(again.n_iter, got.n_iter, "{name}");
        assert_eq!(again.feature_distance, got.feature_distance, "{name}");
        // Writing is deterministic, and loading then saving reproduces the same bytes.
        assert_eq!(
            back.to_bytes().unwrap(),
            std::fs::read(&path).unwrap(),
            "{name}"
        );
    }
    let names: Vec<_> = std::fs::read_dir(&dir.0)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    assert!(
        names.iter().all(|n| n.ends_with(".gkpca")),
        "temporary files left: {names:?}"
    );
}

#[test]
fn the_stored_settings_drive_denoise() {
    let noisy = poses(40, 3, 0.2);
    let all = models();
    let (_, m) = all.iter().find(|(n, _)| *n == "kpca_nearest").unwrap();
    let o = m.preimage_options().unwrap();
    assert_eq!((o.max_iter, o.tol, o.init), (40, 1e-5, Start::Nearest));
    let d = m.denoise(noisy.view()).unwrap();
    assert!(d.n_iter.iter().all(|&n| n <= 40));
    // Other settings give another result: the stored ones are really used.
    let mut m2 = m.clone();
    m2.params_mut().set("max_iter", 1);
    m2.params_mut().set("init", "input");
    assert_ne!(m2.denoise(noisy.view()).unwrap().poses, d.poses);
    let (_, j) = all.iter().find(|(n, _)| *n == "kpca_jobs").unwrap();
    assert_eq!(j.n_jobs().unwrap(), Some(2));
    let (_, g) = all.iter().find(|(n, _)| *n == "greedy_subset").unwrap();
    assert_eq!(g.preimage_options().unwrap().tol, 1e-5); // read from `preimage_tol`
    assert_eq!(g.params().get("tol"), Some(&JsonValue::Null)); // the selection tolerance
}

#[test]
fn the_native_pipeline_matches_the_engine() {
    // What examples/denoise.rs does: model file + .npy in, .npy out.
    let dir = TempDir::new("pipeline");
    let noisy = poses(70, 4, 0.1);
    npy::write(dir.0.join("in.npy"), noisy.view()).unwrap();
    for (name, m) in models() {
        let mp = dir.0.join(format!("{name}.gkpca"));
        m.save(&mp).unwrap();
        let x = npy::read(dir.0.join("in.npy")).unwrap();
        let out = Model::load(&mp).unwrap().denoise(x.view()).unwrap();
        npy::write(dir.0.join("out.npy"), out.poses.view()).unwrap();
        let back = npy::read(dir.0.join("out.npy")).unwrap();
        assert_eq!(back, reference_denoise(&m, &noisy), "{name}");
    }
}

// ------------------------------------------------------------------------------------------
// damaged files
// ------------------------------------------------------------------------------------------

fn small_blob(kind: &str) -> Vec<u8> {
    let all = models();
    let (_, m) = all.into_iter().find(|(n, _)| *n == kind).unwrap();
    m.to_bytes().unwrap()
}

fn split(blob: &[u8]) -> (u32, serde_json::Map<String, JsonValue>, Vec<u8>) {
    let version = u32::from_le_bytes(blob[8..12].try_into().unwrap());
    let hlen = u64::from_le_bytes(blob[12..20].try_into().unwrap()) as usize;
    let start = header_offset(version);
    let header = serde_json::from_slice(&blob[start..start + hlen]).unwrap();
    let JsonValue::Object(header) = header else {
        panic!()
    };
    (version, header, blob[start + hlen..].to_vec())
}

/// Re-assembles a file, with a correct checksum and length for `data`.
fn join(version: u32, mut header: serde_json::Map<String, JsonValue>, data: &[u8]) -> Vec<u8> {
    header.insert("data_crc32".into(), crc32(data).into());
    header.insert("data_nbytes".into(), data.len().into());
    raw_join(version, &serde_json::to_vec(&header).unwrap(), data)
}

fn raw_join(version: u32, header: &[u8], data: &[u8]) -> Vec<u8> {
    let mut out = b"GKPCAMDL".to_vec();
    out.extend_from_slice(&version.to_le_bytes());
    out.extend_from_slice(&(header.len() as u64).to_le_bytes());
    if version >= 2 {
        out.extend_from_slice(&crc32(header).to_le_bytes());
    }
    out.extend_from_slice(header);
    out.extend_from_slice(data);
    out
}

#[track_caller]
fn fails(blob: &[u8], pattern: &str) -> String {
    match Model::from_bytes(blob) {
        Ok(_) => panic!("a damaged file loaded (expected an error with {pattern:?})"),
        Err(e) => {
            assert!(matches!(e, GkpcaError::Format(_)), "{e:?}");
            let msg = e.to_string();
            assert!(
                msg.contains(pattern),
                "{msg:?} does not mention {pattern:?}"
            );
            msg
        }
    }
}

#[test]
fn every_truncation_fails() {
    for kind in ["pca", "greedy_subset"] {
        let blob = small_blob(kind);
        assert!(Model::from_bytes(&blob).is_ok());
        for cut in 0..blob.len() {
            fails(&blob[..cut], "truncated");
        }
    }
}

#[test]
fn every_flipped_data_byte_fails_the_checksum() {
    let blob = small_blob("pca");
    let (_, _, data) = split(&blob);
    let start = blob.len() - data.len();
    for i in start..blob.len() {
        let mut b = blob.clone();
        b[i] ^= 0x10;
        fails(&b, "checksum");
    }
}

#[test]
fn flipped_header_bytes_never_panic() {
    let blob = small_blob("kpca");
    let (_, _, data) = split(&blob);
    let mut errors = 0;
    for i in 0..blob.len() - data.len() {
        let mut b = blob.clone();
        b[i] ^= 0x01;
        if Model::from_bytes(&b).is_err() {
            errors += 1;
        }
    }
    // Most header bytes are structure (magic, lengths, keys, punctuation): their damage shows.
    assert!(
        errors * 10 > 7 * (blob.len() - data.len()),
        "{errors} errors"
    );
}

#[test]
fn prefix_damage_is_named() {
    let blob = small_blob("pca");
    let (_, header, data) = split(&blob);
    let mut b = blob.clone();
    b[0] = b'X';
    fails(&b, "magic");
    fails(
        &join(FORMAT_VERSION + 1, header.clone(), &data),
        "newer than this gkpca supports",
    );
    fails(&join(0, header.clone(), &data), "unknown format version 0");
    let mut b = blob.clone();
    b[12..20].copy_from_slice(&u64::MAX.to_le_bytes());
    fails(&b, "header (length");
    let mut b = blob.clone();
    b[12..20].copy_from_slice(&(70u64 << 20).to_le_bytes());
    fails(&b, "header");
    fails(&raw_join(1, b"{\"format\": ", &data), "not valid JSON");
    fails(&raw_join(1, b"[1, 2]", &data), "not a JSON object");
    fails(&raw_join(1, &[0xff, 0xfe], &data), "not valid JSON");
}

#[test]
fn header_tampering_is_named() {
    let blob = small_blob("kpca");
    let (v, header, data) = split(&blob);
    let edit = |f: &dyn Fn(&mut serde_json::Map<String, JsonValue>)| {
        let mut h = header.clone();
        f(&mut h);
        join(v, h, &data)
    };
    let arr =
        |h: &mut serde_json::Map<String, JsonValue>, name: &str, key: &str, val: JsonValue| {
            h["arrays"][name][key] = val;
        };
    fails(&edit(&|h| h.remove("params").map(drop).unwrap()), "params");
    fails(&edit(&|h| h["format"] = "other".into()), "gkpca-model");
    fails(
        &edit(&|h| h["estimator"] = "os.system".into()),
        "unknown estimator",
    );
    fails(&edit(&|h| arr(h, "alpha", "dtype", "<f4".into())), "dtype");
    fails(
        &edit(&|h| arr(h, "alpha", "dtype", "<i8".into())),
        "expected \"<f8\"",
    );
    fails(
        &edit(&|h| arr(h, "alpha", "offset", 4.into())),
        "multiple of 8",
    );
    fails(
        &edit(&|h| arr(h, "alpha", "offset", (1u64 << 40).into())),
        "past the end",
    );
    fails(
        &edit(&|h| {
            arr(
                h,
                "alpha",
                "shape",
                serde_json::json!([1u64 << 40, 1u64 << 40]),
            )
        }),
        "",
    );
    fails(
        &edit(&|h| arr(h, "alpha", "shape", serde_json::json!([160]))),
        "where array \"alpha\" (shape [160]) ends",
    );
    fails(
        &edit(&|h| arr(h, "alpha", "shape", serde_json::json!([-1, 6]))),
        "shape",
    );
    fails(
        &edit(&|h| arr(h, "alpha", "shape", serde_json::json!([6, 160]))),
        "inconsistent",
    );
    fails(
        &edit(&|h| {
            h["arrays"]
                .as_object_mut()
                .unwrap()
                .remove("col_mean")
                .map(drop)
                .unwrap()
        }),
        "after array \"eigenvalues\"",
    );
    fails(&edit(&|h| h["scalars"]["k_mean"] = "x".into()), "k_mean");
    fails(
        &edit(&|h| h["scalars"]["kernel_params"]["sigma"] = (-1.0).into()),
        "sigma",
    );
    fails(
        &edit(&|h| h["scalars"]["kernel_params"]["kernel"] = "sigmoid".into()),
        "kernel",
    );
    fails(&edit(&|h| h["params"]["max_iter"] = 0.into()), "max_iter");
    fails(&edit(&|h| h["params"]["tol"] = (-1.0).into()), "tol");
    // Settings this crate does not know load, but de-noising refuses them by name.
    let x = poses(5, 9, 0.1);
    for (key, value, phrase) in [
        ("init", JsonValue::from("random"), "init is \"random\""),
        ("preimage", JsonValue::from("spline"), "preimage=\"spline\""),
        ("preimage_lambda", JsonValue::from(-0.1), "preimage_lambda"),
        ("n_neighbors", JsonValue::from(0), "n_neighbors"),
    ] {
        let m = Model::from_bytes(&edit(&|h| h["params"][key] = value.clone())).unwrap();
        let msg = m.denoise(x.view()).unwrap_err().to_string();
        assert!(msg.contains(phrase), "{msg}");
    }
    // A model kind's required parameters: a learned pre-image needs its arrays (and the
    // arrays need `preimage="learned"`, see learned_preimage_needs_its_parameter).
    fails(
        &edit(&|h| h["params"]["preimage"] = "learned".into()),
        "learned pre-image's arrays are missing",
    );
    fails(
        &edit(&|h| h["params"].as_object_mut().unwrap().clear()),
        "n_components is missing",
    );
    fails(&edit(&|h| h["scalars"]["window"] = 0.into()), "window");
    fails(
        &edit(&|h| h["scalars"]["window"] = 3.into()),
        "windows of 3",
    );
    fails(&edit(&|h| h["params"]["n_jobs"] = 0.into()), "n_jobs");
    // data_nbytes and data_crc32 themselves
    let mut h = header.clone();
    h["data_crc32"] = (u64::from(crc32(&data)) ^ 1).into();
    fails(
        &raw_join(v, &serde_json::to_vec(&h).unwrap(), &data),
        "checksum",
    );
    let mut h = header.clone();
    h["data_nbytes"] = (data.len() + 8).into();
    fails(
        &raw_join(v, &serde_json::to_vec(&h).unwrap(), &data),
        "truncated?",
    );
    // Non-finite values behind a valid checksum.
    let off = header["arrays"]["alpha"]["offset"].as_u64().unwrap() as usize;
    let mut d = data.clone();
    d[off + 16..off + 24].copy_from_slice(&f64::NAN.to_le_bytes());
    fails(&join(v, header.clone(), &d), "non-finite");
    // Unknown header keys and arrays are ignored (forward-compatible additions).
    let mut h = header.clone();
    h.insert("comment".into(), "hello".into());
    assert!(Model::from_bytes(&join(v, h, &data)).is_ok());
}

#[test]
fn greedy_record_damage_is_named() {
    let blob = small_blob("greedy_subset");
    let (v, header, data) = split(&blob);
    let off = header["arrays"]["basis_indices"]["offset"]
        .as_u64()
        .unwrap() as usize;
    let mut d = data.clone();
    d[off..off + 8].copy_from_slice(&(-3i64).to_le_bytes());
    fails(&join(v, header.clone(), &d), "negative");
    let mut h = header.clone();
    h["scalars"]["stop"] = "bored".into();
    fails(&join(v, h, &data), "stop");
    let mut h = header.clone();
    h["scalars"]["seed"] = (-1).into();
    fails(&join(v, h, &data), "seed");
    let mut h = header.clone();
    h["arrays"]["residual_max"]["shape"] = serde_json::json!([3]);
    fails(
        &join(v, h, &data),
        "after array \"residual_max\" (shape [3])",
    );
}

#[test]
fn load_and_save_report_the_path() {
    let dir = TempDir::new("paths");
    let missing = dir.0.join("missing.gkpca");
    let e = Model::load(&missing).unwrap_err();
    assert!(matches!(e, GkpcaError::Io { .. }) && e.to_string().contains("missing.gkpca"));
    let bad = dir.0.join("bad.gkpca");
    std::fs::write(&bad, b"GKPCAMDL\x01").unwrap();
    let e = Model::load(&bad).unwrap_err();
    assert!(e.to_string().contains("bad.gkpca") && e.to_string().contains("truncated"));
    // Saving onto a directory fails and leaves nothing behind.
    std::fs::create_dir(dir.0.join("d.gkpca")).unwrap();
    let m = Model::pca(Pca::fit(poses(10, 5, 0.1).view(), 2).unwrap());
    assert!(matches!(
        m.save(dir.0.join("d.gkpca")),
        Err(GkpcaError::Io { .. })
    ));
    let left = std::fs::read_dir(&dir.0).unwrap().count();
    assert_eq!(left, 2, "a temporary file was left behind");
}

#[test]
fn npy_errors_are_clear() {
    let a = poses(3, 6, 0.0);
    let good = npy::to_bytes(a.view());
    assert_eq!(npy::from_bytes(&good).unwrap(), a);
    let e = |b: &[u8]| npy::from_bytes(b).unwrap_err().to_string();
    assert!(e(b"hello").contains("not an NPY file"));
    assert!(e(&good[..good.len() - 3]).contains("truncated"));
    let swap = |from: &str, to: &str| {
        let h = String::from_utf8(good[10..good.len() - 8 * a.len()].to_vec()).unwrap();
        let mut b = good[..10].to_vec();
        b.extend_from_slice(h.replacen(from, to, 1).as_bytes());
        b.extend_from_slice(&good[good.len() - 8 * a.len()..]);
        b
    };
    assert!(e(&swap("<f8", "<f4")).contains("float64"));
    let one_d = swap("(3, 5)", "(15,  )");
    assert!(e(&one_d).contains("2-D"));
}

// ------------------------------------------------------------------------------------------
// windows and the further pre-images
// ------------------------------------------------------------------------------------------

/// The `n - w + 1` windows of `w` consecutive frames, one per row (frame by frame).
fn stack(x: &Array2<f64>, w: usize) -> Array2<f64> {
    let (n, d) = x.dim();
    Array2::from_shape_fn((n - w + 1, w * d), |(i, c)| x[[i + c / d, c % d]])
}

/// Overlap averaging written out directly: frame t is the mean of the copies of it in
/// every window that holds it.
fn average(z: &Array2<f64>, n: usize, w: usize, d: usize) -> Array2<f64> {
    Array2::from_shape_fn((n, d), |(t, j)| {
        let lo = t.saturating_sub(w - 1);
        let hi = t.min(n - w);
        let s: f64 = (lo..=hi).map(|i| z[[i, (t - i) * d + j]]).sum();
        s / (hi - lo + 1) as f64
    })
}

#[test]
fn windows_and_every_preimage_round_trip_and_match_the_engine() {
    use gkpca::preimage::{self, LearnedOptions, LearnedPreimage, Start};
    let x = poses(60, 2, 0.0);
    let noisy = poses(40, 3, 0.15);
    let gauss = KernelSpec::gaussian(1.2).unwrap();
    let kopts = KpcaOptions {
        n_components: 8,
        eigen_solver: EigenSolver::Dense,
    };
    for w in [1usize, 3] {
        let xw = stack(&x, w);
        let nw = stack(&noisy, w);
        let kp = KernelPca::fit(xw.view(), gauss, kopts).unwrap();
        let kt = PreimageOptions {
            n_neighbors: 7,
            ..Default::default()
        }
        .validate()
        .unwrap();
        let fp = PreimageOptions {
            init: Start::KwokTsang,
            lambda: 0.05,
            n_neighbors: 7,
            ..Default::default()
        }
        .validate()
        .unwrap();
        let learned =
            LearnedPreimage::fit(&kp, &LearnedOptions::default().validate().unwrap()).unwrap();
        let cases: Vec<(&str, Array2<f64>)> = vec![
            (
                "kwok-tsang",
                preimage::kwok_tsang::denoise(&kp, nw.view(), &kt, None)
                    .unwrap()
                    .poses,
            ),
            (
                "fixed-point",
                preimage::fixed_point::denoise(&kp, nw.view(), &fp, None)
                    .unwrap()
                    .poses,
            ),
            ("learned", learned.denoise(&kp, nw.view()).unwrap().poses),
        ];
        for (name, engine) in cases {
            let mut m = Model::kernel_pca(kp.clone(), &kopts, &PreimageOptions::default());
            m.set_window(w).unwrap();
            match name {
                "learned" => m.set_learned_preimage(Some(learned.clone())).unwrap(),
                "kwok-tsang" => {
                    m.params_mut().set("preimage", "kwok-tsang");
                    m.params_mut().set("n_neighbors", 7);
                }
                _ => {
                    m.params_mut().set("preimage", "fixed-point");
                    m.params_mut().set("init", "kwok-tsang");
                    m.params_mut().set("preimage_lambda", 0.05);
                    m.params_mut().set("n_neighbors", 7);
                }
            }
            let back = Model::from_bytes(&m.to_bytes().unwrap()).unwrap();
            assert_eq!(back.window(), w);
            assert_eq!(back.n_features(), x.ncols());
            let got = back.denoise(noisy.view()).unwrap();
            let want = average(&engine, noisy.nrows(), w, x.ncols());
            let err = (&got.poses - &want)
                .iter()
                .fold(0.0f64, |a, v| a.max(v.abs()));
            assert!(err < 1e-12, "{name} w={w}: {err}");
            assert_eq!(got.n_iter.len(), noisy.nrows() - w + 1);
            // the explicit plan gives the same
            let (method, opts) = back.preimage_method().unwrap();
            let again = back
                .denoise_method(noisy.view(), method, &opts, None)
                .unwrap();
            assert_eq!(again.poses, got.poses);
            assert_eq!(method.name(), name);
        }
    }
    // PCA with a window, and too short a motion
    let p = Pca::fit(stack(&x, 4).view(), 3).unwrap();
    let mut m = Model::pca(p.clone());
    m.set_window(4).unwrap();
    let back = Model::from_bytes(&m.to_bytes().unwrap()).unwrap();
    let got = back.denoise(noisy.view()).unwrap().poses;
    let want = average(&p.denoise(stack(&noisy, 4).view()).unwrap(), 40, 4, 5);
    assert!((&got - &want).iter().all(|v| v.abs() < 1e-12));
    let e = back.denoise(noisy.slice(ndarray::s![..3, ..])).unwrap_err();
    assert!(e.to_string().contains("window"), "{e}");
}

/// The header is covered by its own checksum (format 2): editing it without fixing the
/// checksum is refused; version 1 files (no header checksum) still load.
#[test]
fn the_header_checksum_detects_tampering_and_version_1_still_loads() {
    let blob = small_blob("kpca");
    assert_eq!(u32::from_le_bytes(blob[8..12].try_into().unwrap()), 2);
    let (_, header, data) = split(&blob);
    let text = serde_json::to_string(&JsonValue::Object(header.clone())).unwrap();
    // change a parameter, keep the length and the data checksum: only the header CRC sees it
    let edited = text.replacen("\"n_jobs\":null", "\"n_jobs\":2", 1);
    assert_ne!(edited, text, "the kpca model stores n_jobs=null");
    let mut tampered = blob[..12].to_vec();
    tampered.extend_from_slice(&(edited.len() as u64).to_le_bytes());
    tampered.extend_from_slice(&blob[20..24]); // the old header checksum
    tampered.extend_from_slice(edited.as_bytes());
    tampered.extend_from_slice(&data);
    fails(&tampered, "header checksum");
    // the same file as version 1 (no header CRC) loads and de-noises identically
    let old = raw_join(1, text.as_bytes(), &data);
    let a = Model::from_bytes(&old).unwrap();
    let b = Model::from_bytes(&blob).unwrap();
    let x = poses(7, 3, 0.1);
    assert_eq!(
        a.denoise(x.view()).unwrap().poses,
        b.denoise(x.view()).unwrap().poses
    );
    assert!(PREFIX_LEN < header_offset(2));
}

/// Array sections must tile the data section: an offset pointing into another array, or a gap,
/// is refused by name.
#[test]
fn overlapping_or_gapped_sections_are_refused() {
    let blob = small_blob("kpca");
    let (v, header, data) = split(&blob);
    let mut h = header.clone();
    h["arrays"]["eigenvalues"]["offset"] = h["arrays"]["alpha"]["offset"].clone();
    fails(&join(v, h, &data), "overlaps");
    let mut h = header.clone();
    let mut longer = data.clone();
    longer.extend_from_slice(&[0u8; 8]);
    h["arrays"]["x_train"]["offset"] =
        (h["arrays"]["x_train"]["offset"].as_u64().unwrap() + 8).into();
    let msg = Model::from_bytes(&join(v, h, &longer))
        .unwrap_err()
        .to_string();
    assert!(msg.contains("gap") || msg.contains("overlaps"), "{msg}");
}

/// A learned pre-image's arrays without `preimage="learned"` (e.g. `"params": {}`) are refused
/// instead of silently becoming a fixed-point model.
#[test]
fn learned_preimage_needs_its_parameter() {
    use gkpca::preimage::{LearnedOptions, LearnedPreimage};
    let x = poses(120, 2, 0.02);
    let opts = KpcaOptions {
        n_components: 5,
        eigen_solver: EigenSolver::Dense,
    };
    let kp = KernelPca::fit(x.view(), KernelSpec::gaussian(0.9).unwrap(), opts).unwrap();
    let learned =
        LearnedPreimage::fit(&kp, &LearnedOptions::default().validate().unwrap()).unwrap();
    let mut m = Model::kernel_pca(kp, &opts, &PreimageOptions::default());
    m.set_learned_preimage(Some(learned)).unwrap();
    let blob = m.to_bytes().unwrap();
    assert!(Model::from_bytes(&blob).is_ok());
    let (v, header, data) = split(&blob);
    let mut h = header.clone();
    h["params"]["preimage"] = "fixed-point".into();
    fails(&join(v, h.clone(), &data), "holds a learned pre-image");
    h["params"].as_object_mut().unwrap().remove("preimage");
    fails(&join(v, h, &data), "holds a learned pre-image");
}

/// A model whose values are finite but overflow when de-noising reports it instead of
/// returning infinities.
#[test]
fn non_finite_output_is_an_error() {
    let x = poses(40, 4, 0.02);
    let p = Pca::fit(x.view(), 2).unwrap();
    let mean = p.mean().mapv(|_| 1.5e308);
    let big = Pca::from_parts(
        mean,
        p.components().to_owned(),
        p.explained_variance().to_owned(),
    )
    .unwrap();
    let m = Model::pca(big);
    let noisy = x.mapv(|v| v * 1e308 + 1.7e308);
    let err = m.denoise(noisy.view()).unwrap_err().to_string();
    assert!(err.contains("non-finite"), "{err}");
}

/// The skeleton description (joint names, fps, units) survives a round trip; a malformed one
/// is refused.
#[test]
fn the_motion_entry_round_trips_and_is_checked() {
    let mut m = Model::from_bytes(&small_blob("pca")).unwrap();
    let info = serde_json::json!({"joint_names": ["hip", "knee"], "fps": 120.0, "units": "cm"});
    m.set_motion(Some(info.clone())).unwrap();
    let back = Model::from_bytes(&m.to_bytes().unwrap()).unwrap();
    assert_eq!(back.motion(), Some(&info));
    assert!(
        m.set_motion(Some(serde_json::json!({"fps": -1.0})))
            .is_err()
    );
    let (v, mut h, data) = split(&m.to_bytes().unwrap());
    h["motion"]["joint_names"] = serde_json::json!([1, 2]);
    fails(&join(v, h, &data), "joint_names");
}
