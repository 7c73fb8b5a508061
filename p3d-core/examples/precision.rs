//! Diagnostic: how far the float32 forward pass is from a float64 run of the same network,
//! and how far the golden (PyTorch float32) outputs are from both. `corr` is the correlation
//! of the two error fields. Run: `cargo run --release -p p3d-core --example precision`.
use p3d_core::weights::testweights_from_file;
use p3d_core::*;
fn flat(t: &Tensor) -> Vec<f64> {
    t.to_dtype(DType::F64)
        .unwrap()
        .flatten_all()
        .unwrap()
        .to_vec1()
        .unwrap()
}
fn main() {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../fixtures/model/p3depth_forward.safetensors"
    );
    let cfg = P3DepthConfig::nyu();
    let sd = testweights_from_file(path, &cfg).unwrap();
    let g = candle_core::safetensors::load(path, &Device::Cpu).unwrap();
    let m32 = P3Depth::from_state_dict(sd.clone(), &cfg, &Device::Cpu).unwrap();
    let vb = VarBuilder::from_tensors(weights::canonicalize(sd), DType::F64, &Device::Cpu);
    let m64 = P3Depth::new(vb, &cfg).unwrap();
    for case in ["clean", "odd"] {
        let x = &g[&format!("{case}.input")];
        let a = m32.forward(x).unwrap();
        let b = m64.forward(x).unwrap();
        for (n, t32, t64) in [
            ("encoder.layer4", &a.encoder_layer4, &b.encoder_layer4),
            ("depth_feat", &a.depth_feat, &b.depth_feat),
            ("offset_feat", &a.offset_feat, &b.offset_feat),
            ("depth_init", &a.depth_init, &b.depth_init),
        ] {
            let r = flat(&g[&format!("{case}.{n}")]);
            let (x32, x64) = (flat(t32), flat(t64));
            let e1: Vec<f64> = r.iter().zip(&x64).map(|(a, b)| a - b).collect();
            let e2: Vec<f64> = x32.iter().zip(&x64).map(|(a, b)| a - b).collect();
            let nrm = |e: &[f64]| e.iter().map(|v| v * v).sum::<f64>().sqrt();
            let mx = |e: &[f64]| e.iter().fold(0f64, |m, v| m.max(v.abs()));
            let dot: f64 = e1.iter().zip(&e2).map(|(a, b)| a * b).sum();
            let e3: Vec<f64> = r.iter().zip(&x32).map(|(a, b)| a - b).collect();
            println!(
                "{case}.{n}: max ref-64 {:.3e} 32-64 {:.3e} ref-32 {:.3e} corr {:.3}",
                mx(&e1),
                mx(&e2),
                mx(&e3),
                dot / nrm(&e1) / nrm(&e2)
            );
        }
    }
}
