//! The Winograd convolutions against the direct ones and float64, their epilogues and
//! inputs formed as they are read, on both tiles and both product paths.

use candle_core::{CustomOp1, DType, Device, Tensor};

use super::{f2x2, f4x4};
use crate::ops::testutil::*;
use crate::ops::*;

#[test]
fn winograd_matches_direct_convolution() {
    // Odd and even sizes (partial edge tiles), pad 0 and 1, one and several blocks.
    for (c, h, w, o, pad) in [
        (4, 9, 8, 6, 1),
        (3, 6, 7, 4, 0),
        (5, 3, 3, 2, 1),
        (8, 41, 23, 16, 1),
    ] {
        let x = Tensor::randn(0f32, 1., (2, c, h, w), &Device::Cpu).unwrap();
        let wt = Tensor::randn(0f32, 1., (o, c, 3, 3), &Device::Cpu).unwrap();
        let u = winograd_filter(&wt).unwrap();
        let a = conv3x3_winograd(&x, &u, pad, None).unwrap();
        let b = x.conv2d(&wt, pad, 1, 1, 1).unwrap();
        assert_eq!(a.dims(), b.dims());
        let d: f32 = (a - b)
            .unwrap()
            .abs()
            .unwrap()
            .flatten_all()
            .unwrap()
            .max(0)
            .unwrap()
            .to_scalar()
            .unwrap();
        assert!(d < 1e-4, "{c} {h} {w} {o} {pad}: {d}");
    }
}

/// F(4x4,3x3) against the float64 direct convolution: odd and even sizes (partial edge
/// tiles in both directions), pad 0, 1 and 2, one and several blocks, batches. Its
/// rounding is 4-7x F(2x2)'s here (measured 3e-7 to 1.6e-6 of max |ref|; that is why
/// the model uses it on few layers): bounded by 10x F(2x2)'s and 1e-5.
#[test]
fn winograd4_matches_float64_direct_convolution() {
    for (c, h, w, o, pad) in [
        (4, 9, 8, 6, 1),
        (3, 6, 7, 4, 0),
        (5, 3, 3, 2, 1),
        (2, 1, 1, 3, 2),
        (8, 41, 23, 16, 1),
        (64, 30, 37, 40, 1),
    ] {
        let x = Tensor::randn(0f32, 1., (2, c, h, w), &Device::Cpu)
            .unwrap()
            .abs()
            .unwrap();
        let wt =
            (Tensor::randn(0f32, 1., (o, c, 3, 3), &Device::Cpu).unwrap() / (9.0 * c as f64).sqrt()).unwrap();
        let reference = f64_conv(&x, &wt, pad, 1);
        let f4 = conv3x3_winograd(&x, &winograd4_filter(&wt).unwrap(), pad, None).unwrap();
        let f2 = conv3x3_winograd(&x, &winograd_filter(&wt).unwrap(), pad, None).unwrap();
        assert_eq!(f4.dims(), reference.dims());
        let (e4, e2) = (rel_err(&f4, &reference), rel_err(&f2, &reference));
        eprintln!("winograd4 {c}->{o} {h}x{w} pad {pad}: F(4x4) {e4:.1e}, F(2x2) {e2:.1e}");
        assert!(
            e4 < 1e-5 && e4 <= 10.0 * e2.max(1e-7),
            "{c} {h} {w} {o} {pad}: {e4:e} (F(2x2) {e2:e})"
        );
    }
}

/// The F(4x4) convolution's epilogue, applied as each output row is written, gives the
/// bits of the separate pass.
#[test]
fn winograd4_epilogue_matches_the_separate_pass() {
    let (c, o, h, w) = (40, 48, 13, 11);
    let x = Tensor::randn(0f32, 1., (2, c, h, w), &Device::Cpu).unwrap();
    let wt = (Tensor::randn(0f32, 1., (o, c, 3, 3), &Device::Cpu).unwrap() / 20.0).unwrap();
    let u = winograd4_filter(&wt).unwrap();
    let convs: [(&str, EpiConv); 1] = [("F(4x4)", Box::new(|e| conv3x3_winograd(&x, &u, 1, e).unwrap()))];
    assert_epilogue_matches_the_separate_pass(o, &convs);
}

/// The tile is the filter's: a (16, O, C) filter runs the F(2x2) op and a (36, O, C)
/// one the F(4x4) op (the bits of each op run directly), plain and upsampled-as-read;
/// a filter of any other size is refused, not misread.
#[test]
fn each_winograd_filter_runs_by_its_own_tile() {
    let x = Tensor::randn(0f32, 1., (1, 4, 8, 9), &Device::Cpu).unwrap();
    let low = Tensor::randn(0f32, 1., (1, 4, 4, 5), &Device::Cpu).unwrap();
    let wt = Tensor::randn(0f32, 1., (6, 4, 3, 3), &Device::Cpu).unwrap();
    let (u2, u4) = (
        flat(&winograd_filter(&wt).unwrap()),
        flat(&winograd4_filter(&wt).unwrap()),
    );
    fn direct(op: &impl CustomOp1, x: &Tensor) -> Tensor {
        x.get(0)
            .unwrap()
            .apply_op1_no_bwd(op)
            .unwrap()
            .unsqueeze(0)
            .unwrap()
    }
    let f2 = f2x2::WinogradConv {
        u: &u2,
        o: 6,
        pad: 1,
        epi: None,
        up: None,
    };
    let f4 = f4x4::Winograd4Conv {
        u: &u4,
        o: 6,
        pad: 1,
        epi: None,
        up: None,
    };
    assert!(bits(conv3x3_winograd_f32(&x, &u2, 6, 1, None).unwrap()) == bits(direct(&f2, &x)));
    assert!(bits(conv3x3_winograd_f32(&x, &u4, 6, 1, None).unwrap()) == bits(direct(&f4, &x)));
    assert!(
        bits(direct(&f2, &x)) != bits(direct(&f4, &x)),
        "the two tiles round differently"
    );
    let up = upsample_bilinear2x(&low).unwrap();
    for u in [&u2, &u4] {
        let want = conv3x3_winograd_f32(&up, u, 6, 1, None).unwrap();
        let got = conv3x3_winograd_up2x_f32(&low, None, u, 6, 1, None).unwrap();
        assert!(
            bits(got) == bits(want),
            "{} positions, upsampled as read",
            u.len() / 24
        );
    }
    for len in [25 * 24, 16 * 24 - 1, 0] {
        let err = conv3x3_winograd_f32(&x, &vec![0.0; len], 6, 1, None)
            .unwrap_err()
            .to_string();
        assert!(err.contains("neither F(2x2)"), "{len}: {err}");
    }
}

/// The float32 Winograd convolution's epilogue, applied as each output row is written
/// (plain and upsampled-as-read input), gives the bits of the separate pass.
#[test]
fn winograd_epilogue_matches_the_separate_pass() {
    let (c, o, h, w) = (40, 48, 13, 11);
    let x = Tensor::randn(0f32, 1., (2, c, h, w), &Device::Cpu).unwrap();
    let low = Tensor::randn(0f32, 1., (2, c - 4, 7, 6), &Device::Cpu).unwrap();
    let extra = Tensor::randn(0f32, 1., (2, 4, 14, 12), &Device::Cpu).unwrap();
    let wt = (Tensor::randn(0f32, 1., (o, c, 3, 3), &Device::Cpu).unwrap() / 20.0).unwrap();
    let u = winograd_filter(&wt).unwrap();
    let convs: [(&str, EpiConv); 2] = [
        ("plain", Box::new(|e| conv3x3_winograd(&x, &u, 1, e).unwrap())),
        (
            "upsampled as read",
            Box::new(|e| conv3x3_winograd_up2x(&low, Some(&extra), &u, 1, e).unwrap()),
        ),
    ];
    assert_epilogue_matches_the_separate_pass(o, &convs);
}

/// The Winograd convolutions of an upsampled input with channels appended, read as
/// they go, give the same bits as the convolution of the formed input, on all paths:
/// odd sizes (the taps' edges), pad 0 and 1, one and many blocks, no appended channels.
#[test]
fn winograd_of_upsampled_input_matches_the_formed_input() {
    for (cl, ce, hl, wl, o, pad) in [
        (6, 4, 5, 7, 8, 1),
        (40, 0, 23, 9, 33, 1),
        (33, 3, 17, 30, 48, 0),
        (256, 4, 12, 35, 130, 1),
    ] {
        let low = Tensor::randn(0f32, 1., (2, cl, hl, wl), &Device::Cpu).unwrap();
        let extra = Tensor::randn(0f32, 1., (2, ce, 2 * hl, 2 * wl), &Device::Cpu).unwrap();
        let extra = (ce > 0).then_some(&extra);
        let up = upsample_bilinear2x(&low).unwrap();
        let formed = match extra {
            Some(e) => Tensor::cat(&[&up, e], 1).unwrap(),
            None => up,
        };
        let wt = (Tensor::randn(0f32, 1., (o, cl + ce, 3, 3), &Device::Cpu).unwrap() / 30.0).unwrap();
        let u = winograd_filter(&wt).unwrap();
        let case = format!("{cl}+{ce} channels at {hl}x{wl} -> {o}, pad {pad}");
        let want = conv3x3_winograd(&formed, &u, pad, None).unwrap();
        let got = conv3x3_winograd_up2x(&low, extra, &u, pad, None).unwrap();
        assert_eq!(got.dims(), want.dims(), "{case}");
        assert!(bits(got) == bits(want), "float32 path, {case}");
        let u4 = winograd4_filter(&wt).unwrap();
        let want = conv3x3_winograd(&formed, &u4, pad, None).unwrap();
        let got = conv3x3_winograd_up2x(&low, extra, &u4, pad, None).unwrap();
        assert!(bits(got) == bits(want), "float32 F(4x4), {case}");
        if crate::amx::available() {
            let f = WinogradAmxFilter::new(&u).unwrap();
            let want = conv3x3_winograd_amx(&formed, &f, pad, None).unwrap();
            let got = conv3x3_winograd_amx_up2x(&low, extra, &f, pad, None).unwrap();
            assert!(bits(got) == bits(want), "AMX path, {case}");
        }
    }
    // Appended channels of the wrong size are an error, not a misread.
    let low = Tensor::zeros((1, 4, 5, 6), DType::F32, &Device::Cpu).unwrap();
    let bad = Tensor::zeros((1, 2, 10, 11), DType::F32, &Device::Cpu).unwrap();
    let u = winograd_filter(&Tensor::zeros((3, 6, 3, 3), DType::F32, &Device::Cpu).unwrap()).unwrap();
    let err = conv3x3_winograd_up2x(&low, Some(&bad), &u, 1, None)
        .unwrap_err()
        .to_string();
    assert!(err.contains("appended channels"), "{err}");
}
