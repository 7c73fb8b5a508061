//! Helpers of the convolution tests: values and bits of a tensor, the distance from a
//! float64 reference, and the check that an epilogue applied as a kernel writes gives the
//! bits of the separate pass.

use candle_core::{DType, Device, Tensor};

use super::{channel_affine, Act, Epilogue};

pub(super) fn flat(x: &Tensor) -> Vec<f32> {
    x.flatten_all().unwrap().to_vec1().unwrap()
}

/// The largest |a - b| (a float32, b the float64 reference) relative to max |b|.
pub(super) fn rel_err(a: &Tensor, b: &Tensor) -> f64 {
    let a: Vec<f32> = a.flatten_all().unwrap().to_vec1().unwrap();
    let b: Vec<f64> = b.flatten_all().unwrap().to_vec1().unwrap();
    let scale = b.iter().fold(0f64, |m, v| m.max(v.abs()));
    a.iter()
        .zip(&b)
        .fold(0f64, |m, (&x, &y)| m.max((x as f64 - y).abs()))
        / scale
}

/// Asserts that the AMX result lies within `factor` times the float32 one's distance
/// from the float64 `reference` (at least 1e-7 of it), printing both distances.
pub(super) fn assert_amx_as_close(what: &str, amx: &Tensor, f32: &Tensor, reference: &Tensor, factor: f64) {
    assert_eq!(amx.dims(), reference.dims(), "{what}");
    let (amx_err, f32_err) = (rel_err(amx, reference), rel_err(f32, reference));
    eprintln!("{what}: AMX {amx_err:.1e}, float32 {f32_err:.1e}");
    assert!(
        amx_err <= factor * f32_err.max(1e-7),
        "{what}: AMX {amx_err:e}, f32 {f32_err:e}"
    );
}

/// The float64 direct convolution of `x` by `w` (both float32), the reference.
pub(super) fn f64_conv(x: &Tensor, w: &Tensor, pad: usize, stride: usize) -> Tensor {
    let f64 = |t: &Tensor| t.to_dtype(DType::F64).unwrap();
    f64(x).conv2d(&f64(w), pad, stride, 1, 1).unwrap()
}

/// A tensor's values as bits, for bit-exact comparisons.
pub(super) fn bits(t: Tensor) -> Vec<u32> {
    let v: Vec<f32> = t.flatten_all().unwrap().to_vec1().unwrap();
    v.into_iter().map(f32::to_bits).collect()
}

/// A convolution that applies `Some(epilogue)` as it writes its output.
pub(super) type EpiConv<'a> = Box<dyn Fn(Option<&Epilogue>) -> Tensor + 'a>;

/// Each of `convs` (O outputs) with the epilogue applied as it writes gives the bits of
/// the separate [`channel_affine`] pass: bias + BatchNorm and bias alone, each activation.
pub(super) fn assert_epilogue_matches_the_separate_pass(o: usize, convs: &[(&str, EpiConv)]) {
    let v = |seed: f64| Tensor::randn(seed as f32, 1f32, o, &Device::Cpu).unwrap();
    let (b, a, t) = (
        v(0.0),
        v(1.0).reshape((1, o, 1, 1)).unwrap(),
        v(-1.0).reshape((1, o, 1, 1)).unwrap(),
    );
    for (name, conv) in convs {
        for act in [Act::None, Act::Relu, Act::Elu] {
            for (bias, scale, shift) in [(Some(&b), Some(&a), Some(&t)), (Some(&b), None, None)] {
                let epi = Epilogue::new(bias, scale, shift, act).unwrap();
                let apart = channel_affine(&conv(None), bias, scale, shift, act).unwrap();
                assert!(bits(conv(Some(&epi))) == bits(apart), "{name} {act:?}");
            }
        }
    }
}
