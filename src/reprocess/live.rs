//! `gaze reprocess` of a live run on gaze's own perception (`[live] perception = "images"`;
//! its metadata says `frames = "on arrival"`): the recorded images and IMU samples perceived
//! again as the run perceived them — by [`OwnPerception`], the two images of a pair joined
//! by their camera stamp (each was logged when it arrived, often in different steps), the
//! IMU by its sensor stamps, the images rectified by the profile's `[stereo.calibration]`
//! if it has one — and each pair tracked at the instant the run took it, after that step's
//! other arrivals, as the live loop took it. Its VO starts at the camera's pose of the last
//! `/tf` before the first pair (the rig's measured pose, as the run's VO started at it);
//! each frame is recorded with the `/tf` pose last known, and the controller samples the
//! frames as they come ([`FrameClock::Arrival`]).
//!
//! Which pairs the run took, and when: each frame's `/cam0/camera_info` is logged at the
//! frame's instant and stamped with its images' stamp ([`taken_pairs`]). A pair is tracked
//! at the instant the run took it, once the walk is past it (the IMU samples that came in
//! that step are in); a pair the run skipped for a newer one is skipped again (the newest
//! wins, counted as the run counted it); a pair the run took whose images the recording
//! lacks (its image budget) is counted as without images. A recording made before its
//! camera info carried the images' stamp has no such record: each pair is then tracked in
//! the step it completed in.
//!
//! Everything that is not perception is copied as for a simulated run ([`super`]): the
//! servos, `/tf`, the run's `/events` (the pairing's counts among them) but its VO's
//! tracking entries, which are written anew. Units: ns of the run's clock, SI.

use std::collections::{BTreeSet, VecDeque};
use std::path::Path;

use nalgebra::Isometry3;

use super::{
    FrameWriter, ReprocessError, ReprocessReport, Walker, controller_and_start, copy_message,
    imu_sample, keep_event, live_perception, perceive, replaced, tf_pose,
};
use crate::experiment::RailExperiment;
use crate::experiment::own_perception::OwnPerception;
use crate::experiment::recording::RailRecorder;
use crate::experiment::run;
use crate::experiment::schedule::FrameClock;
use crate::record::messages::{CameraCalibration, RawImage, timestamp_ns};
use crate::record::reader::decode;
use crate::record::{Recording, topics};

/// The pairs a live run took: (the frame's instant on the run's clock, its images' stamp),
/// in order, from each frame's camera info (module doc); `None` for a recording whose
/// camera info is stamped with the run's clock (made before it carried the images').
pub(super) fn taken_pairs(
    recording: &mut Recording,
) -> Result<Option<VecDeque<(u64, u64)>>, ReprocessError> {
    let path = recording.path().to_path_buf();
    let mut taken = VecDeque::new();
    recording.for_each(&[topics::CAM0_INFO.name], 0..u64::MAX, &mut |m| {
        let info =
            decode::<CameraCalibration>(&path, topics::CAM0_INFO.name, m.header.log_time, m.data)?;
        taken.push_back((
            m.header.log_time,
            timestamp_ns(info.message.timestamp.as_ref()),
        ));
        Ok(())
    })?;
    let run_clock = taken.iter().all(|(t_ns, stamp_ns)| t_ns == stamp_ns);
    Ok((!run_clock).then_some(taken))
}

/// The walk through a live recording (module doc).
pub(super) struct LiveWalk<'a> {
    path: &'a str,
    own: OwnPerception,
    /// The pairs the run took, those not yet tracked ([`taken_pairs`]).
    taken: Option<VecDeque<(u64, u64)>>,
    /// A pair to track at this instant, once a later message shows that the step's other
    /// arrivals are in.
    pending_ns: Option<u64>,
    /// The camera's pose of the last `/tf` (the rig's measured pose).
    last_pose: Isometry3<f64>,
    held_since: Option<u64>,
    writer: FrameWriter,
    left_out: BTreeSet<String>,
}

impl<'a> LiveWalk<'a> {
    pub(super) fn new(
        exp: &RailExperiment,
        out: RailRecorder,
        taken: Option<VecDeque<(u64, u64)>>,
        path: &'a str,
    ) -> Result<LiveWalk<'a>, ReprocessError> {
        let (controller, start) = controller_and_start(exp, path)?;
        let own = live_perception(exp, path)?;
        Ok(LiveWalk {
            path,
            own,
            taken,
            pending_ns: None,
            // Before any `/tf`: the profile's camera at the controller's initial angles.
            last_pose: start,
            held_since: None,
            writer: FrameWriter::new(
                out,
                controller,
                run::schedule(exp).step_ns,
                FrameClock::Arrival,
            ),
            left_out: BTreeSet::new(),
        })
    }

    /// The pair that completed at `t_ns`, tracked and written.
    fn frame(&mut self, t_ns: u64) -> Result<(), ReprocessError> {
        let seen = perceive(&mut self.own, self.path, t_ns, &self.last_pose)?;
        let index = self.writer.report.frames;
        self.writer
            .write(t_ns, index, self.last_pose, &seen, self.held_since)
    }

    /// A pair of `stamp_ns` completed at `log_time_ns`: to be tracked when the run took it
    /// (or, without a record of that, in the step it completed in).
    fn completed(&mut self, stamp_ns: u64, log_time_ns: u64) {
        let Some(taken) = &mut self.taken else {
            self.pending_ns = Some(log_time_ns);
            return;
        };
        // Pairs the run took that never completed here: their images are not recorded.
        while let Some(&(_, taken_stamp_ns)) = taken.front()
            && taken_stamp_ns < stamp_ns
        {
            taken.pop_front();
            self.writer.report.frames_without_images += 1;
        }
        if let Some(&(t_ns, taken_stamp_ns)) = taken.front()
            && taken_stamp_ns == stamp_ns
        {
            taken.pop_front();
            self.pending_ns = Some(t_ns);
        }
        // Otherwise the run skipped this pair: a newer one replaces it.
    }

    /// The pending pair, if it is due before `log_time_ns`.
    fn catch_up(&mut self, log_time_ns: u64) -> Result<(), ReprocessError> {
        match self.pending_ns {
            Some(t_ns) if t_ns < log_time_ns => {
                self.pending_ns = None;
                self.frame(t_ns)
            }
            _ => Ok(()),
        }
    }
}

impl Walker for LiveWalk<'_> {
    fn message(
        &mut self,
        topic: &str,
        log_time_ns: u64,
        publish_time_ns: u64,
        data: &[u8],
    ) -> Result<(), ReprocessError> {
        self.catch_up(log_time_ns)?;
        if replaced(topic, false, &mut self.writer.report) {
            return Ok(());
        }
        let path = Path::new(self.path);
        let message = (topic, log_time_ns, data);
        match topic {
            t if t == topics::EVENTS.name => {
                let report = &mut self.writer.report;
                if !keep_event(path, message, &mut self.held_since, report)? {
                    return Ok(());
                }
            }
            t if t == topics::TF.name => {
                if let Some(pose) = tf_pose(path, message)? {
                    self.last_pose = pose;
                }
            }
            t if t == topics::IMU.name => {
                let (stamp_ns, w, a) = imu_sample(path, message)?;
                self.own.imu(stamp_ns, &w, &a);
            }
            t if t == topics::CAM0_IMAGE.name || t == topics::CAM1_IMAGE.name => {
                let camera = u8::from(t == topics::CAM1_IMAGE.name);
                let image = decode::<RawImage>(path, topic, log_time_ns, data)?.message;
                let stamp_ns = timestamp_ns(image.timestamp.as_ref());
                let size = (image.width, image.height, image.step);
                if self
                    .own
                    .image(camera, stamp_ns, log_time_ns, size, image.data.to_vec())
                {
                    self.completed(stamp_ns, log_time_ns);
                }
            }
            _ => {}
        }
        let message = (topic, log_time_ns, publish_time_ns, data);
        copy_message(&mut self.writer, &mut self.left_out, message)
    }

    /// Tracks the last pair and closes the new recording.
    fn finish(mut self) -> Result<ReprocessReport, ReprocessError> {
        self.catch_up(u64::MAX)?;
        let counts = self.own.counts();
        let never_completed = self.taken.as_ref().map_or(0, |t| t.len() as u64);
        self.writer.report.frames_without_images +=
            counts.unpaired_cam0 + counts.unpaired_cam1 + never_completed;
        self.writer.out.finish()?;
        self.writer.report.topics_left_out = self.left_out.into_iter().collect();
        Ok(self.writer.report)
    }

    fn report(&mut self) -> &mut ReprocessReport {
        &mut self.writer.report
    }
}
