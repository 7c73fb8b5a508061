//! The architecture's parameter schema: every weight key of the official checkpoint with
//! its shape and kind, for a configuration (the strict checks and the test weights read it).

use crate::config::P3DepthConfig;

/// What a parameter is, for the test-weight spec and BN folding.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ParamKind {
    ConvWeight,
    ConvBias,
    BnWeight,
    BnBias,
    BnRunningMean,
    BnRunningVar,
}

impl ParamKind {
    pub fn is_batchnorm(self) -> bool {
        matches!(
            self,
            ParamKind::BnWeight | ParamKind::BnBias | ParamKind::BnRunningMean | ParamKind::BnRunningVar
        )
    }
}

/// One entry of the architecture's state dict (canonical key, without `net.`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ParamSpec {
    pub key: String,
    pub shape: Vec<usize>,
    pub kind: ParamKind,
}

struct SchemaBuilder(Vec<ParamSpec>);

impl SchemaBuilder {
    fn conv(&mut self, prefix: &str, cin: usize, cout: usize, k: usize, bias: bool) {
        self.0.push(ParamSpec {
            key: format!("{prefix}.weight"),
            shape: vec![cout, cin, k, k],
            kind: ParamKind::ConvWeight,
        });
        if bias {
            self.0.push(ParamSpec {
                key: format!("{prefix}.bias"),
                shape: vec![cout],
                kind: ParamKind::ConvBias,
            });
        }
    }

    fn bn(&mut self, prefix: &str, c: usize) {
        for (name, kind) in [
            ("weight", ParamKind::BnWeight),
            ("bias", ParamKind::BnBias),
            ("running_mean", ParamKind::BnRunningMean),
            ("running_var", ParamKind::BnRunningVar),
        ] {
            self.0.push(ParamSpec {
                key: format!("{prefix}.{name}"),
                shape: vec![c],
                kind,
            });
        }
    }

    fn ftb(&mut self, p: &str, cin: usize, mid: usize) {
        self.conv(&format!("{p}.conv1"), cin, mid, 3, true);
        self.conv(&format!("{p}.conv_branch.1"), mid, mid, 3, true);
        self.bn(&format!("{p}.conv_branch.2"), mid);
        self.conv(&format!("{p}.conv_branch.4"), mid, mid, 3, true);
    }

    fn ffm(&mut self, p: &str, cin: usize, mid: usize, out: usize) {
        self.ftb(&format!("{p}.ftb1"), cin, mid);
        self.ftb(&format!("{p}.ftb2"), mid, out);
    }

    fn ao(&mut self, p: &str, cin: usize, out: usize) {
        self.conv(&format!("{p}.adapt_conv.0"), cin, cin / 2, 3, true);
        self.bn(&format!("{p}.adapt_conv.1"), cin / 2);
        self.conv(&format!("{p}.adapt_conv.3"), cin / 2, out, 3, true);
    }
}

/// Every parameter the configured architecture has, in the official module order, with
/// canonical keys (the official names without the Lightning `net.` prefix; `coords` and
/// `num_batches_tracked` are not parameters of the port).
pub fn schema(cfg: &P3DepthConfig) -> Vec<ParamSpec> {
    let mut s = SchemaBuilder(Vec::new());
    s.conv("encoder.conv1", 3, 64, 7, false);
    s.bn("encoder.bn1", 64);
    let mut inplanes = 64;
    for (li, (&n, planes)) in cfg.backbone.blocks().iter().zip([64, 128, 256, 512]).enumerate() {
        for i in 0..n {
            let p = format!("encoder.layer{}.{i}", li + 1);
            s.conv(&format!("{p}.conv1"), inplanes, planes, 1, false);
            s.bn(&format!("{p}.bn1"), planes);
            s.conv(&format!("{p}.conv2"), planes, planes, 3, false);
            s.bn(&format!("{p}.bn2"), planes);
            s.conv(&format!("{p}.conv3"), planes, planes * 4, 1, false);
            s.bn(&format!("{p}.bn3"), planes * 4);
            if i == 0 {
                s.conv(&format!("{p}.downsample.0"), inplanes, planes * 4, 1, false);
                s.bn(&format!("{p}.downsample.1"), planes * 4);
            }
            inplanes = planes * 4;
        }
    }
    s.ftb("decoder.conv", 2048, 512);
    s.conv("decoder.conv1", 512, 256, 3, true);
    s.ffm("decoder.ffm2_depth", 1024, 256, 256);
    s.ffm("decoder.ffm1_depth", 512, 256, 256);
    s.ffm("decoder.ffm0_depth", 256, 256, 256);
    if cfg.multiscale_adjustment {
        s.ao("decoder.outconv_depth", 260, 4);
        for l in ["lpg5", "lpg4", "lpg3", "lpg2"] {
            s.conv(&format!("decoder.{l}.reduce_feat"), 256, 4, 1, false);
        }
    } else {
        s.ao("decoder.outconv_depth", 256, 4);
    }
    s.ffm("decoder.ffm2_offset", 1024, 256, 256);
    s.ffm("decoder.ffm1_offset", 512, 256, 256);
    s.ffm("decoder.ffm0_offset", 256, 256, 256);
    s.ao("decoder.outconv_offset", 256, 4);
    s.0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schema_resnet101_counts() {
        let s = schema(&P3DepthConfig::nyu());
        assert!(s.iter().any(|p| p.key == "encoder.layer3.22.bn3.running_var"));
        assert!(!s.iter().any(|p| p.key == "encoder.layer3.23.conv1.weight"));
        let ao = s
            .iter()
            .find(|p| p.key == "decoder.outconv_depth.adapt_conv.0.weight")
            .unwrap();
        assert_eq!(ao.shape, vec![130, 260, 3, 3]);
    }
}
