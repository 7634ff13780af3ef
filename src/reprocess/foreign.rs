//! `gaze reprocess` of a recording gaze did not write: an MCAP file converted from a ROS 1
//! bag of a real rig (`mcap convert`), with the stereo camera's `sensor_msgs/Image` (mono8)
//! and the IMU's `sensor_msgs/Imu` on the topics of the profile's `[ros.topics]`. gaze's
//! own perception ([`OwnPerception`], as a live rig with `[live] perception = "images"`
//! runs it) tracks the images and the VO estimates, into a gaze recording with the images
//! and IMU samples in gaze's encodings, `/gaze/features`, the overlays and `/vo/*`.
//!
//! Such a file holds no configuration, so `--experiment FILE` is required: its profile
//! names the camera (`[stereo]`, with `[stereo.calibration]` for an unrectified pair) and
//! the topics, its `[tracker]` and `[vo]` the front end's and the VO's settings
//! (`--set` changes them as for gaze's own recordings). There is no ground truth and no
//! rig: the VO starts at the profile's camera pose at the controller's initial angles, the
//! controller samples each frame's tracks as it comes, on the bag's clock, for their terms
//! (open loop), and the topics that are not the camera's or the IMU's are left out (and
//! reported).
//!
//! Every frame is tracked: a file is read as fast as the front end goes, so no pair is
//! skipped for a newer one; an image without its partner is counted and said in
//! `/events`, as live. Time: the output's log times are the bag's less its first message's
//! (the run's clock from 0); the images and IMU samples keep their ROS stamps.

use std::collections::BTreeSet;
use std::path::Path;

use nalgebra::{Isometry3, Vector3};

use super::{
    FrameWriter, ReprocessError, ReprocessOptions, ReprocessReport, Walker, controller_and_start,
    live_perception, perceive, provenance, rebuild, walk_all,
};
use crate::experiment::own_perception::{self, OwnPerception};
use crate::experiment::recording::RailRecorder;
use crate::experiment::schedule::FrameClock;
use crate::experiment::sink::{CameraImage, RunSink};
use crate::experiment::{FrontEndKind, RailExperiment, run};
use crate::record::header::SourceFile;
use crate::record::ros1;
use crate::record::{RecorderOptions, Recording};

/// The experiment a recording gaze did not write (at `path`) is reprocessed with:
/// `--experiment`'s, with the settings set (required: nothing else names the camera).
pub(super) fn experiment(
    path: &str,
    options: &ReprocessOptions,
) -> Result<(RailExperiment, SourceFile), ReprocessError> {
    let Some(file) = &options.experiment else {
        return Err(ReprocessError::Foreign {
            path: path.to_string(),
            reason: "give --experiment FILE: its profile names the camera and the topics ([stereo], [ros.topics])"
                .to_string(),
        });
    };
    let sources = SourceFile {
        path: file.clone(),
        text: crate::config::read(file)?,
    };
    let mut exp = rebuild(&sources, None, &serde_json::Value::Null, &options.sets)?;
    exp.front_end = FrontEndKind::Image;
    // What runs is gaze's own perception on the images, its frames sampled as they come
    // (the new recording's metadata says so).
    exp.profile.live.perception = crate::profile::LivePerception::Images;
    Ok((exp, sources))
}

/// Reprocesses `recording` (at `input`, not gaze's) into `output` (module doc).
pub(super) fn reprocess(
    mut recording: Recording,
    input: &Path,
    output: &Path,
    options: &ReprocessOptions,
    tool: (&str, Option<&str>),
) -> Result<ReprocessReport, ReprocessError> {
    let path = input.display().to_string();
    let foreign = |reason: String| ReprocessError::Foreign {
        path: path.clone(),
        reason,
    };
    let (exp, sources) = experiment(&path, options)?;
    let topics = &exp.profile.ros.topics;
    let names = [topics.cam0.clone(), topics.cam1.clone(), topics.imu.clone()];
    for (k, topic) in names.iter().enumerate() {
        let schema = if k < 2 {
            ros1::IMAGE_SCHEMA
        } else {
            ros1::IMU_SCHEMA
        };
        let Some(channel) = recording.channel(topic) else {
            if k < 2 {
                return Err(foreign(format!(
                    "no {topic} (the profile's ros.topics.cam{k}): no stereo images to reprocess"
                )));
            }
            // Without an IMU the VO predicts no motion; it still tracks.
            continue;
        };
        let what = (
            channel.message_encoding.as_str(),
            channel.schema_name.as_deref().unwrap_or("(no schema)"),
        );
        if what != ("ros1", schema) {
            return Err(foreign(format!(
                "{topic}: {} messages of {}, expected ros1 {schema} (as mcap convert writes a ROS 1 bag)",
                what.0, what.1
            )));
        }
    }
    let settings: Vec<String> = options
        .sets
        .iter()
        .map(|(key, value)| format!("{key} = {value}"))
        .collect();
    let (mut info, _) = provenance(&recording, &path, &sources, &settings, tool);
    info.backend = crate::record::header::Backend::Recording;
    let recorder = RecorderOptions {
        overflow: crate::record::Overflow::Wait,
        ..RecorderOptions::default()
    };
    let out = RailRecorder::create(output, recorder, &exp, true, true, &info)?;
    let origin_ns = recording.time_range_ns().map_or(0, |(first, _)| first);
    let walk = ForeignWalk::new(&exp, out, names, origin_ns, &path);
    let report = ReprocessReport {
        input: input.to_path_buf(),
        output: output.to_path_buf(),
        settings,
        // No end-of-run marker of gaze's to look for: a file with its index is whole.
        input_complete: recording.indexed(),
        foreign: true,
        ..ReprocessReport::default()
    };
    walk_all(&mut recording, output, walk, report)
}

/// The walk through a foreign recording in log-time order (module doc).
struct ForeignWalk<'a> {
    path: &'a str,
    /// cam0's, cam1's and the IMU's topics.
    topics: [String; 3],
    origin_ns: u64,
    own: OwnPerception,
    /// The VO's start: the profile's camera at the controller's initial angles.
    start: Isometry3<f64>,
    writer: FrameWriter,
    left_out: BTreeSet<String>,
}

impl<'a> ForeignWalk<'a> {
    fn new(
        exp: &RailExperiment,
        out: RailRecorder,
        topics: [String; 3],
        origin_ns: u64,
        path: &'a str,
    ) -> Result<ForeignWalk<'a>, ReprocessError> {
        let (controller, start) = controller_and_start(exp, path)?;
        let own = live_perception(exp, path)?;
        let step_ns = run::schedule(exp).step_ns;
        Ok(ForeignWalk {
            path,
            topics,
            origin_ns,
            own,
            start,
            writer: FrameWriter::new(out, controller, step_ns, FrameClock::Arrival),
            left_out: BTreeSet::new(),
        })
    }

    /// The pair just completed, tracked and written.
    fn frame(&mut self, t_ns: u64) -> Result<(), ReprocessError> {
        let seen = perceive(&mut self.own, self.path, t_ns, &self.start)?;
        let index = self.writer.report.frames;
        let pose = seen.estimate.world_from_cam0;
        self.writer.write(t_ns, index, pose, &seen, None)
    }
}

impl Walker for ForeignWalk<'_> {
    fn message(
        &mut self,
        topic: &str,
        log_time_ns: u64,
        _publish_time_ns: u64,
        data: &[u8],
    ) -> Result<(), ReprocessError> {
        let t_ns = log_time_ns.saturating_sub(self.origin_ns);
        let bad = |e: ros1::Ros1Error| ReprocessError::Foreign {
            path: self.path.to_string(),
            reason: format!("{topic} at {log_time_ns} ns: {e}"),
        };
        let camera = self.topics[..2].iter().position(|t| t == topic);
        if let Some(camera) = camera {
            let image = ros1::image(data).map_err(bad)?;
            if image.encoding != "mono8" {
                return Err(ReprocessError::Foreign {
                    path: self.path.to_string(),
                    reason: format!(
                        "{topic} at {log_time_ns} ns: encoding {:?}, gaze's front end takes mono8",
                        image.encoding
                    ),
                });
            }
            let stamp_ns = image.header.stamp_ns();
            let camera = camera as u8;
            self.writer.out.image(
                t_ns,
                &CameraImage {
                    camera,
                    header_stamp_ns: stamp_ns,
                    width: image.width,
                    height: image.height,
                    encoding: &image.encoding,
                    step: image.step,
                    data: &image.data.0,
                },
            )?;
            self.writer.report.messages_copied += 1;
            let size = (image.width, image.height, image.step);
            if self.own.image(camera, stamp_ns, t_ns, size, image.data.0) {
                self.frame(t_ns)?;
            }
        } else if topic == self.topics[2] {
            let imu = ros1::imu(data).map_err(bad)?;
            let vector = |v: &ros1::Vector3| Vector3::new(v.x, v.y, v.z);
            let (w, a) = (
                vector(&imu.angular_velocity),
                vector(&imu.linear_acceleration),
            );
            let stamp_ns = imu.header.stamp_ns();
            self.writer.out.imu(t_ns, stamp_ns, &w, &a)?;
            self.writer.report.messages_copied += 1;
            self.own.imu(stamp_ns, &w, &a);
        } else {
            self.left_out.insert(topic.to_string());
        }
        Ok(())
    }

    /// Closes the new recording, with what the pairing left out in `/events`.
    fn finish(mut self) -> Result<ReprocessReport, ReprocessError> {
        let counts = self.own.counts();
        let end_ns = self.writer.gaze_t_ns;
        own_perception::report(&counts, end_ns, &mut self.writer.out)?;
        self.writer.report.frames_without_images = counts.unpaired_cam0 + counts.unpaired_cam1;
        self.writer.out.finish()?;
        self.writer.report.topics_left_out = self.left_out.into_iter().collect();
        Ok(self.writer.report)
    }

    fn report(&mut self) -> &mut ReprocessReport {
        &mut self.writer.report
    }
}
