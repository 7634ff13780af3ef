//! The image front end: corners detected and tracked in the pixels of a rectified 8-bit
//! stereo pair, as ROVIO's or VINS's front end does, for the rail loop's perception to
//! hand the controller (bearing × stereo depth) and the VO (pixel tracks).
//!
//! Per stereo frame ([`FrontEnd::process`]):
//! 1. **Track.** Every track of the last frame is followed into this cam0 image by
//!    pyramidal Lucas–Kanade (optical-flow-lk) with a forward–backward check: the track is
//!    followed back into the last image from where it landed and dropped when it returns
//!    more than [`FrontEndConfig::fb_threshold_px`] from where it started. The backward
//!    pass is run here, unseeded, rather than by optical-flow-lk's `track_fb`, which seeds
//!    it at the start point: a wrong match that is a local minimum both ways then passes
//!    (in the rotation test a track 21 px off did). A track is dropped too when its
//!    window left the image, the iteration diverged, the window went flat, or the mean
//!    photometric residual exceeds [`FrontEndConfig::max_photometric_error_dn`]. A kept
//!    track keeps its id and ages by one frame.
//! 2. **Detect.** When fewer than [`FrontEndConfig::max_features`] (ROVIO's 25) remain,
//!    Shi–Tomasi corners are found on a grid of cells (at most a few per cell, counting the
//!    tracks already there, so they spread over the image; when that leaves slots free —
//!    texture in a few cells only, as a cluster of features in empty space — the strongest
//!    corners anywhere fill them), at least
//!    [`FrontEndConfig::min_distance_px`] from every track and from each other and scoring
//!    at least [`FrontEndConfig::min_corner_score`] (absolute: sensor noise on a plain
//!    surface must not pass as a corner) and at least a window from the border; the
//!    strongest fill the free slots, with new ids.
//! 3. **Match in cam1** along the same row ([`stereo`]): disparity d, depth f·b/d.
//!
//! Assumes a rectified, undistorted pair of the same size (the shipped profiles' renderer
//! draws pinhole images; distortion and rectification maps are the wiring's business).
//! Pixel positions follow [`super::camera`]: the centre of pixel (u, v) is (u + 0.5, v + 0.5).
//! No time or randomness: the same images give the same output, bit for bit. Units: pixels,
//! grey levels (DN), metres.

pub mod anchor;
pub mod stereo;

use image::GrayImage;
use nalgebra::{Vector2, Vector3};
use optical_flow_lk::{
    Corner, DetectorCapacity, DetectorContext, Grid, TrackParams, TrackResult, TrackStatus,
    TrackerCapacity, TrackerContext,
};

use super::camera::StereoCamera;
use super::tracker::TrackedFeature;
use anchor::{Anchor, AnchorConfig};
use stereo::{Plane, StereoConfig, StereoMiss, match_along_row};

/// optical-flow-lk puts the centre of pixel (u, v) at (u, v); the camera model at
/// (u + 0.5, v + 0.5).
const CRATE_TO_CAMERA_PX: f64 = 0.5;

/// The image front end's settings: a rail experiment's `[tracker]` (with its `anchor` and
/// `stereo` tables) under the same names, validated by [`FrontEndConfig::validate`].
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct FrontEndConfig {
    /// Tracks kept at most (ROVIO: 25).
    pub max_features: usize,
    /// Detection grid: columns × rows of cells over the image.
    pub grid_cols: u32,
    pub grid_rows: u32,
    /// New corners keep at least this far from every track and from each other, px.
    pub min_distance_px: u32,
    /// Shi–Tomasi: a corner scores at least this fraction of the frame's strongest...
    pub quality_level: f32,
    /// ...and at least this much: the minimum eigenvalue of the mean 3 × 3 structure
    /// tensor, (DN/px)². Sensor noise of σ = 2 DN scores about 1–3; the test texture
    /// 20–300.
    pub min_corner_score: f32,
    /// Lucas–Kanade window side (odd), px; pyramid levels (1 = full resolution only);
    /// iterations per level at most.
    pub window_px: usize,
    pub pyramid_levels: usize,
    pub max_iterations: usize,
    /// Largest forward–backward round-trip distance that keeps a track, px.
    pub fb_threshold_px: f32,
    /// Largest mean absolute window residual that keeps a track, DN.
    pub max_photometric_error_dn: f32,
    /// When the grid leaves slots free (texture in a few cells only), the strongest
    /// corners anywhere fill them; `false` keeps to the grid's share per cell.
    pub fill_anywhere: bool,
    /// Align each track to the patch it was anchored on after the frame-to-frame step
    /// ([`anchor`]); `None` tracks from frame to frame only (and drifts).
    pub anchor: Option<AnchorConfig>,
    pub stereo: StereoConfig,
}

impl Default for FrontEndConfig {
    fn default() -> Self {
        FrontEndConfig {
            max_features: 25,
            // 6 × 5 = 30 cells of 125 × 96 px for 25 tracks at 752 × 480.
            grid_cols: 6,
            grid_rows: 5,
            min_distance_px: 20,
            quality_level: 0.01,
            min_corner_score: 10.0,
            window_px: 21,
            // Four levels follow up to about 80 px of motion between frames.
            pyramid_levels: 4,
            max_iterations: 30,
            fb_threshold_px: 1.0,
            max_photometric_error_dn: 20.0,
            fill_anywhere: true,
            anchor: Some(AnchorConfig::default()),
            stereo: StereoConfig::default(),
        }
    }
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum FrontEndError {
    #[error("front end config: {field} = {value}: {reason}")]
    InvalidConfig {
        field: &'static str,
        value: f64,
        reason: &'static str,
    },
    #[error(
        "front end: {camera} is {width} × {height} px, {other} is {other_width} × {other_height} px"
    )]
    CameraMismatch {
        camera: &'static str,
        width: u32,
        height: u32,
        other: &'static str,
        other_width: u32,
        other_height: u32,
    },
    #[error(
        "front end: {camera} image has {got} bytes, expected {expected} (width × height mono8)"
    )]
    ImageSize {
        camera: &'static str,
        expected: usize,
        got: usize,
    },
}

/// A stereo match of a track in cam1.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StereoMatch {
    /// The match in cam1, px (same row as cam0's).
    pub cam1_px: Vector2<f64>,
    pub disparity_px: f64,
    /// f·b/d, m; infinite at zero disparity.
    pub depth_m: f64,
    /// The correlation of the match's whole-pixel peak.
    pub zncc: f64,
}

/// One track in one frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ImageTrack {
    pub id: u64,
    pub cam0_px: Vector2<f64>,
    /// Frames this track has lasted (1 on the frame it was detected).
    pub age_frames: u32,
    /// This frame's match in cam1, if one was found.
    pub stereo: Option<StereoMatch>,
    /// The last finite stereo depth this track had (this frame's or an earlier one), m.
    pub last_depth_m: Option<f64>,
}

/// How many tracks were dropped this frame, by reason.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LostCounts {
    /// The window left the image (in the last frame or this one).
    pub out_of_image: u32,
    /// Lucas–Kanade did not converge.
    pub diverged: u32,
    /// The window went flat.
    pub low_texture: u32,
    /// The backward track returned too far from the start.
    pub forward_backward: u32,
    /// The photometric residual was too large.
    pub photometric: u32,
}

impl LostCounts {
    pub fn total(&self) -> u32 {
        self.out_of_image
            + self.diverged
            + self.low_texture
            + self.forward_backward
            + self.photometric
    }
}

/// Tracks without a cam1 match this frame, by reason.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct StereoMisses {
    pub out_of_image: u32,
    pub flat: u32,
    pub weak: u32,
    pub unrefined: u32,
}

/// What the front end made of one stereo frame.
#[derive(Clone, Debug, PartialEq)]
pub struct FrontEndFrame {
    /// Every live track: the ones followed from the last frame (in their order), then the
    /// new ones (strongest first).
    pub tracks: Vec<ImageTrack>,
    /// New tracks started this frame.
    pub detected: u32,
    pub lost: LostCounts,
    pub stereo_misses: StereoMisses,
    /// Tracks whose alignment to their anchor patch failed this frame and that were
    /// re-anchored on their current patch.
    pub reanchored: u32,
}

impl FrontEndFrame {
    /// The tracks as the rail loop's [`TrackedFeature`]s: position = the cam0 pixel's
    /// normalised ray × the last stereo depth (`initial_depth_m` before any, as ROVIO
    /// initialises a feature), the cam1 pixel when matched this frame; never an outlier
    /// flag (there is no truth here to say so).
    pub(crate) fn tracked_features(
        &self,
        camera: &StereoCamera,
        initial_depth_m: f64,
    ) -> Vec<TrackedFeature> {
        self.tracks
            .iter()
            .map(|t| {
                let n = camera.left.normalised_from_pixel(&t.cam0_px);
                let depth = t.last_depth_m.unwrap_or(initial_depth_m);
                TrackedFeature {
                    id: t.id,
                    left_px: t.cam0_px,
                    right_px: t.stereo.map(|s| s.cam1_px),
                    position_in_cam0_m: Vector3::new(n.x, n.y, 1.0) * depth,
                    age_frames: t.age_frames,
                    outlier: false,
                    track_error_px: None,
                }
            })
            .collect()
    }
}

/// A track between frames, in optical-flow-lk's pixel convention.
#[derive(Clone, Debug, PartialEq)]
struct Track {
    id: u64,
    position: (f32, f32),
    age_frames: u32,
    last_depth_m: Option<f64>,
    /// The patch it is aligned to ([`anchor`]).
    anchor: Option<Anchor>,
}

/// The image front end (module doc). Holds the last cam0 pyramid and the live tracks.
pub struct FrontEnd {
    config: FrontEndConfig,
    width: u32,
    height: u32,
    /// f·b, px·m.
    focal_baseline_px_m: f64,
    tracker: TrackerContext,
    detector: DetectorContext,
    cam0: GrayImage,
    tracks: Vec<Track>,
    next_id: u64,
    /// Scratch: the tracks' positions for the tracker and the detector; the forward
    /// pass's results and positions.
    points: Vec<(f32, f32)>,
    forward: Vec<TrackResult>,
    forward_points: Vec<(f32, f32)>,
}

impl FrontEnd {
    /// A front end for `camera`'s images (both cameras the same size; fx of cam0 and the
    /// baseline give depth from disparity).
    pub fn new(camera: &StereoCamera, config: FrontEndConfig) -> Result<FrontEnd, FrontEndError> {
        config.validate()?;
        let (left, right) = (&camera.left, &camera.right);
        if (left.width, left.height) != (right.width, right.height) {
            return Err(FrontEndError::CameraMismatch {
                camera: "cam0",
                width: left.width,
                height: left.height,
                other: "cam1",
                other_width: right.width,
                other_height: right.height,
            });
        }
        let focal_baseline_px_m = left.fx * camera.baseline_m;
        if !(focal_baseline_px_m.is_finite() && focal_baseline_px_m > 0.0) {
            return Err(FrontEndError::InvalidConfig {
                field: "camera fx × baseline_m",
                value: focal_baseline_px_m,
                reason: "must be positive and finite",
            });
        }
        let (width, height) = (left.width, left.height);
        let cells = config.grid_cols * config.grid_rows;
        Ok(FrontEnd {
            config,
            width,
            height,
            focal_baseline_px_m,
            tracker: TrackerContext::with_capacity(TrackerCapacity {
                width,
                height,
                levels: config.pyramid_levels,
                window_size: config.window_px,
                points: config.max_features,
            }),
            detector: DetectorContext::with_capacity(DetectorCapacity {
                width,
                height,
                min_distance: config.min_distance_px,
                grid_cells: cells,
                existing_points: config.max_features,
            }),
            cam0: GrayImage::new(width, height),
            tracks: Vec::with_capacity(config.max_features),
            next_id: 0,
            points: Vec::with_capacity(config.max_features),
            forward: Vec::with_capacity(config.max_features),
            forward_points: Vec::with_capacity(config.max_features),
        })
    }

    pub fn config(&self) -> &FrontEndConfig {
        &self.config
    }

    /// One stereo frame: `cam0` and `cam1` row-major mono8, width × height each (module doc).
    pub fn process(&mut self, cam0: &[u8], cam1: &[u8]) -> Result<FrontEndFrame, FrontEndError> {
        let expected = self.width as usize * self.height as usize;
        for (camera, pixels) in [("cam0", cam0), ("cam1", cam1)] {
            if pixels.len() != expected {
                return Err(FrontEndError::ImageSize {
                    camera,
                    expected,
                    got: pixels.len(),
                });
            }
        }
        self.cam0.copy_from_slice(cam0);
        self.tracker.advance(&self.cam0, self.config.pyramid_levels);
        let lost = self.track();
        let reanchored = self.align();
        let detected = self.detect();
        let (tracks, stereo_misses) = self.match_stereo(cam0, cam1);
        Ok(FrontEndFrame {
            tracks,
            detected,
            lost,
            stereo_misses,
            reanchored,
        })
    }

    /// Follows the tracks into the new cam0 image (step 1 of the module doc).
    fn track(&mut self) -> LostCounts {
        let mut lost = LostCounts::default();
        if self.tracks.is_empty() {
            return lost;
        }
        self.points.clear();
        self.points.extend(self.tracks.iter().map(|t| t.position));
        let params = TrackParams {
            window_size: self.config.window_px,
            max_iterations: self.config.max_iterations,
            min_eigen_threshold: optical_flow_lk::DEFAULT_MIN_EIGEN_THRESHOLD,
        };
        // The forward pass seeds nothing; so does the backward pass, from the forward
        // result (module doc: optical-flow-lk's own `track_fb` seeds it at the start).
        self.forward.clear();
        self.forward
            .extend_from_slice(self.tracker.track(&self.points, None, params));
        self.forward_points.clear();
        self.forward_points
            .extend(self.forward.iter().map(|r| r.pos));
        let backward = optical_flow_lk::calc_optical_flow_ex(
            self.tracker.next_pyramid(),
            self.tracker.prev_pyramid(),
            &self.forward_points,
            None,
            params,
        );
        let fb_threshold_sq = self.config.fb_threshold_px * self.config.fb_threshold_px;
        for ((forward, back), start) in self.forward.iter_mut().zip(&backward).zip(&self.points) {
            let (dx, dy) = (back.pos.0 - start.0, back.pos.1 - start.1);
            let returned =
                back.status == TrackStatus::Tracked && dx * dx + dy * dy <= fb_threshold_sq;
            if forward.status == TrackStatus::Tracked && !returned {
                forward.status = TrackStatus::FbInconsistent;
            }
        }
        let results = &self.forward;
        let max_error = self.config.max_photometric_error_dn;
        let mut kept = 0;
        for (i, result) in results.iter().enumerate() {
            let counter = match result.status {
                TrackStatus::Tracked if result.error <= max_error => None,
                TrackStatus::Tracked => Some(&mut lost.photometric),
                TrackStatus::OutOfBounds => Some(&mut lost.out_of_image),
                TrackStatus::Diverged => Some(&mut lost.diverged),
                TrackStatus::LowTexture => Some(&mut lost.low_texture),
                TrackStatus::FbInconsistent => Some(&mut lost.forward_backward),
            };
            match counter {
                Some(count) => *count += 1,
                None => {
                    self.tracks.swap(kept, i);
                    let track = &mut self.tracks[kept];
                    track.position = result.pos;
                    track.age_frames += 1;
                    kept += 1;
                }
            }
        }
        self.tracks.truncate(kept);
        lost
    }

    /// Aligns every followed track to its anchor patch (step 1 of the module doc); how many
    /// were re-anchored.
    fn align(&mut self) -> u32 {
        let Some(config) = self.config.anchor else {
            return 0;
        };
        let plane = Plane {
            pixels: self.cam0.as_raw(),
            width: self.width as usize,
            height: self.height as usize,
        };
        let mut reanchored = 0;
        for track in &mut self.tracks {
            let (x, y) = (f64::from(track.position.0), f64::from(track.position.1));
            match track
                .anchor
                .as_mut()
                .and_then(|a| a.align(plane, x, y, &config))
            {
                Some((x, y)) => track.position = (x as f32, y as f32),
                None => {
                    track.anchor = Anchor::at(plane, x, y, &config);
                    reanchored += 1;
                }
            }
        }
        reanchored
    }

    /// Tops the tracks up with new corners (step 2 of the module doc); how many it added.
    fn detect(&mut self) -> u32 {
        let free = self.config.max_features.saturating_sub(self.tracks.len());
        if free == 0 {
            return 0;
        }
        let cells = (self.config.grid_cols * self.config.grid_rows) as usize;
        // First spread over the grid; then, if the view has texture in only a few cells (a
        // cluster of features in empty space), the strongest corners anywhere fill the
        // rest, still `min_distance_px` apart.
        let mut added = self.add_corners(self.config.max_features.div_ceil(cells), free);
        if self.config.fill_anywhere && added < free as u32 {
            added += self.add_corners(free, free - added as usize);
        }
        added
    }

    /// Detects corners with at most `per_cell` in each grid cell (counting the tracks
    /// there) and starts tracks on the strongest `limit`; how many it started.
    fn add_corners(&mut self, per_cell: usize, limit: usize) -> u32 {
        self.points.clear();
        self.points.extend(self.tracks.iter().map(|t| t.position));
        let grid = Grid {
            cols: self.config.grid_cols,
            rows: self.config.grid_rows,
            max_per_cell: per_cell as u32,
        };
        let corners = self.detector.detect_grid(
            &self.cam0,
            grid,
            self.config.quality_level,
            self.config.min_distance_px,
            &self.points,
        );
        // Sorted by descending score: the strongest fill the free slots.
        // A corner within a window of the border would leave the image at the first motion
        // (or at a coarse pyramid level) and be lost at once.
        let border = self.config.window_px as u32;
        let (w, h) = (self.width, self.height);
        let inside =
            |c: &&Corner| c.x >= border && c.y >= border && c.x + border < w && c.y + border < h;
        let min_score = self.config.min_corner_score;
        let positions: Vec<(f32, f32)> = corners
            .iter()
            .filter(|c| c.score >= min_score)
            .filter(inside)
            .take(limit)
            .map(Corner::position)
            .collect();
        let plane = Plane {
            pixels: self.cam0.as_raw(),
            width: w as usize,
            height: h as usize,
        };
        for &position in &positions {
            let anchor = self.config.anchor.and_then(|config| {
                Anchor::at(plane, f64::from(position.0), f64::from(position.1), &config)
            });
            self.tracks.push(Track {
                id: self.next_id,
                position,
                age_frames: 1,
                last_depth_m: None,
                anchor,
            });
            self.next_id += 1;
        }
        positions.len() as u32
    }

    /// Matches every track in cam1 (step 3 of the module doc) and reports the tracks.
    fn match_stereo(&mut self, cam0: &[u8], cam1: &[u8]) -> (Vec<ImageTrack>, StereoMisses) {
        let plane = |pixels| Plane {
            pixels,
            width: self.width as usize,
            height: self.height as usize,
        };
        let (left, right) = (plane(cam0), plane(cam1));
        let mut misses = StereoMisses::default();
        let mut out = Vec::with_capacity(self.tracks.len());
        for track in &mut self.tracks {
            let (x, y) = (f64::from(track.position.0), f64::from(track.position.1));
            let stereo = match match_along_row(left, right, x, y, &self.config.stereo) {
                Ok((disparity_px, zncc)) => {
                    let depth_m = self.focal_baseline_px_m / disparity_px.max(0.0);
                    if depth_m.is_finite() {
                        track.last_depth_m = Some(depth_m);
                    }
                    Some(StereoMatch {
                        cam1_px: Vector2::new(x - disparity_px, y).add_scalar(CRATE_TO_CAMERA_PX),
                        disparity_px,
                        depth_m,
                        zncc,
                    })
                }
                Err(miss) => {
                    *match miss {
                        StereoMiss::OutOfImage => &mut misses.out_of_image,
                        StereoMiss::Flat => &mut misses.flat,
                        StereoMiss::Weak => &mut misses.weak,
                        StereoMiss::Unrefined => &mut misses.unrefined,
                    } += 1;
                    None
                }
            };
            out.push(ImageTrack {
                id: track.id,
                cam0_px: Vector2::new(x, y).add_scalar(CRATE_TO_CAMERA_PX),
                age_frames: track.age_frames,
                stereo,
                last_depth_m: track.last_depth_m,
            });
        }
        (out, misses)
    }
}

impl FrontEndConfig {
    /// Refuses a setting the front end cannot run with, naming it as a rail experiment's
    /// `[tracker]` does (`window_px`, `anchor.max_shift_px`, `stereo.min_zncc`, …). The
    /// bounds are what the algorithms need (an odd window, a quality level that is a
    /// fraction) and, for sizes, far beyond any use, so that memory stays bounded.
    /// Infinite thresholds are allowed: they turn a check off.
    pub fn validate(&self) -> Result<(), FrontEndError> {
        let invalid = |field, value: f64, reason| {
            Err(FrontEndError::InvalidConfig {
                field,
                value,
                reason,
            })
        };
        let count = |field, value: usize, range: std::ops::RangeInclusive<usize>, reason| {
            if range.contains(&value) {
                Ok(())
            } else {
                invalid(field, value as f64, reason)
            }
        };
        let positive = |field, value: f64| {
            if value.is_nan() || value <= 0.0 {
                invalid(field, value, "must be positive")
            } else {
                Ok(())
            }
        };
        count(
            "max_features",
            self.max_features,
            1..=100_000,
            "must be in 1..=100000",
        )?;
        count(
            "grid_cols",
            self.grid_cols as usize,
            1..=64,
            "must be in 1..=64",
        )?;
        count(
            "grid_rows",
            self.grid_rows as usize,
            1..=64,
            "must be in 1..=64",
        )?;
        count(
            "min_distance_px",
            self.min_distance_px as usize,
            0..=1000,
            "must be in 0..=1000 (0: no spacing)",
        )?;
        let quality = f64::from(self.quality_level);
        if !(quality > 0.0 && quality <= 1.0) {
            return invalid(
                "quality_level",
                quality,
                "must be in (0, 1]: a fraction of the strongest corner's score",
            );
        }
        let score = f64::from(self.min_corner_score);
        if !(score >= 0.0 && score.is_finite()) {
            return invalid(
                "min_corner_score",
                score,
                "must be zero or positive and finite, (DN/px)²",
            );
        }
        if self.window_px.is_multiple_of(2) || !(3..=63).contains(&self.window_px) {
            return invalid("window_px", self.window_px as f64, "must be odd, 3..=63");
        }
        count(
            "pyramid_levels",
            self.pyramid_levels,
            1..=8,
            "must be in 1..=8",
        )?;
        count(
            "max_iterations",
            self.max_iterations,
            1..=1000,
            "must be in 1..=1000",
        )?;
        positive("fb_threshold_px", f64::from(self.fb_threshold_px))?;
        positive(
            "max_photometric_error_dn",
            f64::from(self.max_photometric_error_dn),
        )?;
        if let Some(a) = &self.anchor {
            count(
                "anchor.half_window_px",
                a.half_window_px,
                1..=31,
                "must be in 1..=31",
            )?;
            count(
                "anchor.max_iterations",
                a.max_iterations,
                1..=1000,
                "must be in 1..=1000",
            )?;
            positive("anchor.max_shift_px", a.max_shift_px)?;
            positive("anchor.max_residual_dn", a.max_residual_dn)?;
        }
        let s = &self.stereo;
        if !(s.min_disparity_px >= 0.0 && s.min_disparity_px.is_finite()) {
            return invalid(
                "stereo.min_disparity_px",
                s.min_disparity_px,
                "must be zero or positive and finite",
            );
        }
        if !(s.max_disparity_px >= s.min_disparity_px && s.max_disparity_px <= 4096.0) {
            return invalid(
                "stereo.max_disparity_px",
                s.max_disparity_px,
                "must be at least stereo.min_disparity_px and at most 4096",
            );
        }
        count(
            "stereo.half_window_px",
            s.half_window_px,
            1..=31,
            "must be in 1..=31",
        )?;
        if !(s.min_zncc >= -1.0 && s.min_zncc <= 1.0) {
            return invalid(
                "stereo.min_zncc",
                s.min_zncc,
                "must be in [-1, 1] (a correlation)",
            );
        }
        count(
            "stereo.max_iterations",
            s.max_iterations,
            1..=1000,
            "must be in 1..=1000",
        )?;
        Ok(())
    }
}

#[cfg(test)]
mod tests;
