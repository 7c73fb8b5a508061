//! Which RGB frame goes with which depth frame: the toolbox's
//! `get_synched_frames.m`, and BTS's sampling of the matched frames.
//!
//! The rules, as the toolbox applies them to a scene folder's file names:
//! - names are sorted by character code; a name starting with `d` is a depth
//!   frame, `r` an RGB frame, `a` an accelerometer record (the toolbox's
//!   patterns are `^d-*` etc., "d then any number of dashes", so the first
//!   letter alone decides);
//! - a name's timestamp is the text from its 3rd character to the next `-`,
//!   read as a double (MATLAB's `str2double`); differences are taken in doubles;
//! - depth frames are primary, in sorted order; one RGB pointer, starting at
//!   the first RGB frame, moves forward while the next RGB frame is not
//!   farther in time than the current one (a tie moves on), and never back;
//!   the accelerometer pointer likewise.

/// One depth frame with the RGB frame (and accelerometer record) matched to it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SyncedFrame {
    pub depth: String,
    pub rgb: String,
    /// `None` in a scene without accelerometer dumps (the toolbox fails there;
    /// nothing here reads them, so such a scene is still synced).
    pub accel: Option<String>,
}

/// The faulty depth frame of the raw set that BTS's script skips by name.
pub const FAULTY_DEPTH_FRAME: &str = "d-1315166703.129542-2466101449.pgm";

/// BTS's `sample_step`: every 7th matched frame, from the first.
pub const BTS_SAMPLE_STEP: usize = 7;

/// The timestamp of a raw file name, as `str2double(regexp(name(3:end), '-',
/// 'split'){1})`: NaN when the text is not a number (then every difference is
/// NaN, and the toolbox's `>` comparisons are false, as here).
pub fn timestamp(name: &str) -> f64 {
    let rest: String = name.chars().skip(2).collect();
    let text = rest.split('-').next().unwrap_or("").trim();
    // str2double takes decimal numbers with an optional sign and exponent, and
    // Inf/NaN; Rust's parser takes the same forms (it also takes "infinity",
    // which no dump name holds). Both round correctly.
    let numeric = !text.is_empty()
        && text
            .chars()
            .all(|c| c.is_ascii_digit() || matches!(c, '.' | '+' | '-' | 'e' | 'E'))
        || matches!(
            text.to_ascii_lowercase().as_str(),
            "inf" | "+inf" | "-inf" | "nan"
        );
    if numeric {
        text.parse().unwrap_or(f64::NAN)
    } else {
        f64::NAN
    }
}

/// `get_synched_frames` on a scene's file names (any order; other files, such
/// as `INDEX.txt`, are ignored). Errors: no depth frames, or no RGB frames.
pub fn synched_frames<S: AsRef<str>>(names: &[S]) -> Result<Vec<SyncedFrame>, String> {
    let mut sorted: Vec<&str> = names.iter().map(AsRef::as_ref).collect();
    sorted.sort_unstable();
    sorted.dedup();
    let of_kind = |c: char| {
        sorted
            .iter()
            .copied()
            .filter(move |n| n.starts_with(c))
            .collect::<Vec<_>>()
    };
    let (depth, rgb, accel) = (of_kind('d'), of_kind('r'), of_kind('a'));
    if depth.is_empty() {
        return Err("the scene has no depth frames (d-*.pgm)".into());
    }
    if rgb.is_empty() {
        return Err(format!(
            "the scene has {} depth frames but no RGB frames (r-*.ppm)",
            depth.len()
        ));
    }
    let rgb_t: Vec<f64> = rgb.iter().map(|n| timestamp(n)).collect();
    let accel_t: Vec<f64> = accel.iter().map(|n| timestamp(n)).collect();
    let (mut jj, mut kk) = (0usize, 0usize);
    let mut out = Vec::with_capacity(depth.len());
    for name in depth {
        let t = timestamp(name);
        jj = advance(t, &rgb_t, jj);
        if !accel_t.is_empty() {
            kk = advance(t, &accel_t, kk);
        }
        out.push(SyncedFrame {
            depth: name.to_string(),
            rgb: rgb[jj].to_string(),
            accel: accel.get(kk).map(|a| a.to_string()),
        });
    }
    Ok(out)
}

/// The toolbox's pointer step: move on while the next time is not farther.
fn advance(t: f64, times: &[f64], mut at: usize) -> usize {
    let mut diff = (t - times[at]).abs();
    while at + 1 < times.len() {
        let next = (t - times[at + 1]).abs();
        if next > diff {
            break;
        }
        diff = next;
        at += 1;
    }
    at
}

/// One frame BTS's script writes: the 1-based frame number among the scene's
/// depth frames, the matched pair, and the output index (`%05d` in the names).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SampledFrame {
    pub frame_number: usize,
    pub output_index: usize,
    pub frame: SyncedFrame,
}

/// BTS's loop over the matched frames: frames 1, 1 + step, 1 + 2 step, ...;
/// the faulty frame is skipped without using up an output index.
pub fn bts_sample(frames: &[SyncedFrame], step: usize) -> Vec<SampledFrame> {
    let mut index = 0;
    let mut out = Vec::new();
    for (k, frame) in frames.iter().enumerate().step_by(step.max(1)) {
        if frame.depth == FAULTY_DEPTH_FRAME {
            continue;
        }
        out.push(SampledFrame {
            frame_number: k + 1,
            output_index: index,
            frame: frame.clone(),
        });
        index += 1;
    }
    out
}

/// A scene list (BTS's `train_scenes.txt`): one scene name a line; blank lines
/// and surrounding whitespace (a `\r` of Windows line ends) are ignored. A name
/// that is not a plain folder name is refused: it becomes an output folder.
pub fn parse_scene_list(text: &str) -> Result<Vec<String>, String> {
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let name = line.trim();
        if name.is_empty() {
            continue;
        }
        if name == "." || name == ".." || name.contains(['/', '\\', '\0']) {
            return Err(format!(
                "line {}: {name:?} is not a scene folder name (no slashes, not . or ..)",
                n + 1
            ));
        }
        out.push(name.to_string());
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timestamps_read_as_str2double() {
        assert_eq!(timestamp("d-1315166702.662404-2452085951.pgm"), 1315166702.662404);
        assert_eq!(timestamp("r-1315166702.905110-2466000863.ppm"), 1315166702.90511);
        assert!(timestamp("d-abc-1.pgm").is_nan());
        assert!(timestamp("d").is_nan());
        assert!(timestamp("dd").is_nan());
    }

    #[test]
    fn ties_move_to_the_later_rgb_and_the_pointer_never_goes_back() {
        let names = [
            "r-10.0-1.ppm",
            "r-12.0-1.ppm",
            "r-14.0-1.ppm",
            "d-9.0-1.pgm",  // before every RGB: the first
            "d-13.0-1.pgm", // tie between 12 and 14: the later
            "d-12.0-1.pgm", // sorted before 13, so matched first: 12
            "a-0.0-0.dump",
            "INDEX.txt",
        ];
        let f = synched_frames(&names).unwrap();
        let pairs: Vec<(&str, &str)> = f.iter().map(|s| (s.depth.as_str(), s.rgb.as_str())).collect();
        assert_eq!(
            pairs,
            [
                ("d-12.0-1.pgm", "r-12.0-1.ppm"),
                ("d-13.0-1.pgm", "r-14.0-1.ppm"),
                ("d-9.0-1.pgm", "r-14.0-1.ppm"), // "d-9" sorts last; the pointer stays at 14
            ]
        );
        assert!(f.iter().all(|s| s.accel.as_deref() == Some("a-0.0-0.dump")));
    }

    #[test]
    fn scenes_without_depth_or_rgb_are_errors() {
        assert!(synched_frames(&["r-1.0-1.ppm"]).unwrap_err().contains("no depth"));
        assert!(synched_frames(&["d-1.0-1.pgm"]).unwrap_err().contains("no RGB"));
        assert_eq!(
            synched_frames(&["d-1.0-1.pgm", "r-1.0-1.ppm"]).unwrap()[0].accel,
            None
        );
    }

    #[test]
    fn sampling_skips_the_faulty_frame_without_using_an_index() {
        let frame = |d: &str| SyncedFrame {
            depth: d.into(),
            rgb: "r".into(),
            accel: None,
        };
        let mut frames: Vec<SyncedFrame> = (0..15).map(|k| frame(&format!("d-{k}"))).collect();
        frames[7] = frame(FAULTY_DEPTH_FRAME);
        let s = bts_sample(&frames, 7);
        let got: Vec<(usize, usize)> = s.iter().map(|f| (f.frame_number, f.output_index)).collect();
        assert_eq!(got, [(1, 0), (15, 1)]);
    }

    #[test]
    fn scene_lists() {
        assert_eq!(
            parse_scene_list("a_0001\r\n\n b_0002 \n").unwrap(),
            ["a_0001", "b_0002"]
        );
        assert!(parse_scene_list("../etc\n").is_err());
        assert!(parse_scene_list("..\n").is_err());
    }
}
