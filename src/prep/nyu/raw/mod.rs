//! NYU Depth v2's raw Kinect dumps to BTS's `sync` training set: what BTS's
//! MATLAB script `utils/sync_project_frames_multi_threads.m` writes with the NYU
//! toolbox, frame for frame and pixel for pixel, without MATLAB.
//!
//! The data flow of one scene, module by module:
//!
//! ```text
//! scene (folder or zip members) -> matching (get_synched_frames, every 7th frame)
//!   -> io::pnm (d-*.pgm little-endian, r-*.ppm) -> project (project_depth_map)
//!   -> rgb_%05d.jpg + sync_depth_%05d.png (uint16(depth * 1000)) [-> the fill]
//! ```
//!
//! - [`scene`]: where a scene's files are ([`RawSet::discover`]), [`archive`]:
//!   zip members read in place;
//! - [`matching`]: the toolbox's frame matching and BTS's sampling;
//! - [`camera`] and [`project`]: `camera_params.m` and `project_depth_map.m`;
//! - this file: the plan of a run ([`plan`]), one frame's outputs ([`sync_frame`])
//!   and the list files ([`write_lists`]).
//!
//! Output names are BTS's: `<out>/<scene>/rgb_%05d.jpg` and
//! `<out>/<scene>/sync_depth_%05d.png`, numbered from 0 in the order the script
//! writes them, and a list `/<scene>/rgb_%05d.jpg /<scene>/sync_depth_%05d.png
//! 518.8579` per frame. With a `completed` folder, each frame's depth filled by
//! the toolbox's colorization (as `p3d-tools inpaint` fills it) goes to
//! `<completed>/<scene>/sync_depth_%05d.png`, with its own list.
pub mod archive;
pub mod camera;
pub mod matching;
pub mod project;
pub mod scene;

pub use matching::{
    bts_sample, parse_scene_list, synched_frames, timestamp, SampledFrame, SyncedFrame, BTS_SAMPLE_STEP,
    FAULTY_DEPTH_FRAME,
};
pub use project::{project_depth_map, sync_depth_mm, Projected};
pub use scene::{RawSet, Scene};

use crate::batch::Done;
use crate::error::{Error, Result};
use crate::io::pnm::{decode_pgm16, decode_ppm8, ByteOrder};
use crate::io::{write_atomically, write_png16, DepthScale};
use crate::prep::inpaint::FileFiller;
use crate::prep::nyu::split::{DEPTH_PNG_SCALE, FOCAL};
use camera::{HEIGHT, WIDTH};
use std::io::Write;
use std::path::{Path, PathBuf};

/// How the undistorted RGB is stored.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, clap::ValueEnum, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SyncRgb {
    /// JPEG at MATLAB imwrite's default quality 75 (4:2:0): BTS's files
    Jpg,
    /// The same pixels losslessly, 8-bit RGB PNG (what the JPEG encoder was given)
    Png,
}

impl SyncRgb {
    pub fn extension(self) -> &'static str {
        match self {
            SyncRgb::Jpg => "jpg",
            SyncRgb::Png => "png",
        }
    }
}

/// The options of a run; [`SyncStamp`] records those that change the files.
pub struct SyncOptions {
    /// BTS's `sample_step` (7).
    pub step: usize,
    pub rgb: SyncRgb,
    /// Where the filled depth goes, if anywhere.
    pub completed: Option<PathBuf>,
    /// The fill of `completed`, as `inpaint` fills (its options, its count of 10 m pixels).
    pub filler: FileFiller,
    /// Rewrite outputs that exist.
    pub overwrite: bool,
}

/// One output frame of a scene.
#[derive(Clone, Debug)]
pub struct FrameJob {
    pub scene: String,
    pub frame: SampledFrame,
}

/// The frames of every scene in `scenes` (in that order), and the scenes that
/// cannot be synced with the reason (not found, no depth frames, no RGB frames).
pub fn plan(set: &RawSet, scenes: &[String], step: usize) -> (Vec<FrameJob>, Vec<(String, String)>) {
    let mut jobs = Vec::new();
    let mut failed = Vec::new();
    for name in scenes {
        let Some(scene) = set.scenes.get(name) else {
            failed.push((
                name.clone(),
                "scene not found under --raw (no folder of that name, no archive member in such a folder)"
                    .to_string(),
            ));
            continue;
        };
        match synched_frames(&scene.file_names()) {
            Ok(frames) => jobs.extend(bts_sample(&frames, step).into_iter().map(|frame| FrameJob {
                scene: name.clone(),
                frame,
            })),
            Err(why) => failed.push((name.clone(), why)),
        }
    }
    (jobs, failed)
}

/// The names BTS gives output `index` of a scene, relative to the output folder.
pub fn rgb_name(scene: &str, index: usize, rgb: SyncRgb) -> String {
    format!("{scene}/rgb_{index:05}.{}", rgb.extension())
}

pub fn depth_name(scene: &str, index: usize) -> String {
    format!("{scene}/sync_depth_{index:05}.png")
}

/// The list line of one frame, in BTS's train-list format.
pub fn list_line(scene: &str, index: usize, rgb: SyncRgb) -> String {
    format!(
        "/{} /{} {FOCAL}",
        rgb_name(scene, index, rgb),
        depth_name(scene, index)
    )
}

/// One decoded raw frame pair, checked: the toolbox works on 640x480 only.
pub struct RawFrame {
    pub disparity: Vec<u16>,
    pub rgb: Vec<u8>,
}

/// Reads and decodes a frame's two dumps. Errors name the file.
pub fn read_raw_frame(scene: &Scene, frame: &SyncedFrame) -> std::result::Result<RawFrame, String> {
    let depth_bytes = scene.read(&frame.depth)?;
    let depth = decode_pgm16(&depth_bytes, ByteOrder::Little)
        .map_err(|why| format!("{}: {why}", scene.describe(&frame.depth)))?;
    let rgb_bytes = scene.read(&frame.rgb)?;
    let rgb = decode_ppm8(&rgb_bytes).map_err(|why| format!("{}: {why}", scene.describe(&frame.rgb)))?;
    for (name, w, h) in [
        (&frame.depth, depth.width, depth.height),
        (&frame.rgb, rgb.width, rgb.height),
    ] {
        if (w, h) != (WIDTH, HEIGHT) {
            return Err(format!(
                "{}: the frame is {w}x{h}; raw NYU frames are {WIDTH}x{HEIGHT}",
                scene.describe(name)
            ));
        }
    }
    Ok(RawFrame {
        disparity: depth.samples,
        rgb: rgb.samples,
    })
}

/// The undistorted RGB as the chosen format's bytes.
fn encode_rgb(rgb: &[u8], format: SyncRgb) -> std::io::Result<Vec<u8>> {
    match format {
        SyncRgb::Jpg => {
            crate::io::jpeg::encode_rgb_like_opencv(WIDTH, HEIGHT, rgb, crate::io::jpeg::MATLAB_QUALITY)
        }
        SyncRgb::Png => {
            let mut out = Vec::new();
            let mut enc = png::Encoder::new(&mut out, WIDTH as u32, HEIGHT as u32);
            enc.set_color(png::ColorType::Rgb);
            enc.set_depth(png::BitDepth::Eight);
            enc.set_deflate_compression(png::DeflateCompression::FdeflateUltraFast);
            let mut writer = enc.write_header().map_err(std::io::Error::other)?;
            writer.write_image_data(rgb).map_err(std::io::Error::other)?;
            writer.finish().map_err(std::io::Error::other)?;
            Ok(out)
        }
    }
}

/// Writes one frame's outputs under `out` (and the completed map under
/// `opts.completed`), each atomically; outputs that exist are kept unless
/// `opts.overwrite`. Errors name the file and the reason.
pub fn sync_frame(
    set: &RawSet,
    job: &FrameJob,
    out: &Path,
    opts: &SyncOptions,
) -> std::result::Result<Done, String> {
    let index = job.frame.output_index;
    let rgb_path = out.join(rgb_name(&job.scene, index, opts.rgb));
    let depth_path = out.join(depth_name(&job.scene, index));
    let completed_path = opts
        .completed
        .as_ref()
        .map(|c| c.join(depth_name(&job.scene, index)));
    let todo = |p: &Path| opts.overwrite || !p.exists();
    let (do_rgb, do_depth) = (todo(&rgb_path), todo(&depth_path));
    let do_completed = completed_path.as_deref().is_some_and(todo);
    if !(do_rgb || do_depth || do_completed) {
        return Ok(Done::Skipped);
    }
    let scene = &set.scenes[&job.scene];
    let raw = read_raw_frame(scene, &job.frame.frame)?;
    let projected = project_depth_map(&raw.disparity, &raw.rgb);
    if do_rgb {
        let bytes =
            encode_rgb(&projected.rgb, opts.rgb).map_err(|e| format!("{}: {e}", rgb_path.display()))?;
        write_atomically(&rgb_path, |f| f.write_all(&bytes)).map_err(|e| e.to_string())?;
    }
    if do_depth {
        write_png16(&depth_path, WIDTH, HEIGHT, &sync_depth_mm(&projected.depth))
            .map_err(|e| e.to_string())?;
    }
    if let (true, Some(completed)) = (do_completed, &completed_path) {
        // The written files read back exactly as `inpaint --rgb RGB --depth
        // DEPTH --out OUT` reads them (the JPEG decoded, the millimetres
        // divided in float32) and filled by the same code, so the equality
        // with `inpaint` holds by construction; reading them back costs a few
        // ms against the fill's ~0.3 s.
        opts.filler.fill(
            &rgb_path,
            &depth_path,
            completed,
            DepthScale::png(DEPTH_PNG_SCALE),
            false,
        )?;
    }
    Ok(Done::Written)
}

/// The list file name BTS's loaders are pointed at.
pub const LIST_NAME: &str = "nyudepthv2_train_files_with_gt.txt";

/// Writes the list of every planned frame whose files exist: `list` for the
/// `out` tree, and (with `completed`) `completed/LIST_NAME` for the frames whose
/// filled map exists too. The lines are the same relative paths in both, so a
/// BTS-style loader reads RGB from `out` and the dense depth from `completed`.
/// Lines follow the plan: scenes in list order, frames by index.
pub fn write_lists(jobs: &[FrameJob], out: &Path, list: &Path, opts: &SyncOptions) -> Result<(usize, usize)> {
    let mut sync_lines = Vec::new();
    let mut completed_lines = Vec::new();
    for job in jobs {
        let index = job.frame.output_index;
        let present = out.join(rgb_name(&job.scene, index, opts.rgb)).is_file()
            && out.join(depth_name(&job.scene, index)).is_file();
        if !present {
            continue;
        }
        let line = list_line(&job.scene, index, opts.rgb);
        if let Some(c) = &opts.completed {
            if c.join(depth_name(&job.scene, index)).is_file() {
                completed_lines.push(line.clone());
            }
        }
        sync_lines.push(line);
    }
    let write = |path: &Path, lines: &[String]| {
        write_atomically(path, |f| lines.iter().try_for_each(|l| writeln!(f, "{l}")))
    };
    write(list, &sync_lines)?;
    if let Some(c) = &opts.completed {
        write(&c.join(LIST_NAME), &completed_lines)?;
    }
    Ok((sync_lines.len(), completed_lines.len()))
}

/// What a run into a folder was made with (`nyu_sync.json`): a rerun with
/// another step or RGB format would number or name frames differently and mix
/// two sets in one tree, so it is refused.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SyncStamp {
    pub step: usize,
    pub rgb_format: SyncRgb,
}

pub const STAMP_NAME: &str = "nyu_sync.json";

impl SyncStamp {
    /// Refuses a folder made with other options (unless `overwrite`); else
    /// writes the stamp.
    pub fn check_or_write(&self, out: &Path, overwrite: bool) -> Result<()> {
        let path = out.join(STAMP_NAME);
        if let (false, Ok(text)) = (overwrite, std::fs::read_to_string(&path)) {
            let old: SyncStamp = serde_json::from_str(&text)
                .map_err(|e| Error::format(&path, format!("not a nyu sync stamp: {e}")))?;
            if &old != self {
                return Err(Error::format(
                    &path,
                    format!(
                        "this folder was synced with --step {} --rgb-format {}; this run asks for --step {} \
                         --rgb-format {}: use another --out, or --overwrite to redo it",
                        old.step,
                        old.rgb_format.extension(),
                        self.step,
                        self.rgb_format.extension()
                    ),
                ));
            }
            return Ok(());
        }
        let json = serde_json::to_string_pretty(self).expect("the stamp serializes");
        write_atomically(&path, |f| writeln!(f, "{json}"))
    }
}
