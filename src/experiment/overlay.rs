//! The tracked features as image overlays (`/cam0/features`, `/cam1/features`): one
//! `foxglove.ImageAnnotations` per frame and camera, stamped like that frame's image, so
//! that Foxglove's Image panel draws them over `/cam0/image_raw` and `/cam1/image_raw`.
//!
//! Per feature with a pixel in that camera: a circle at the pixel, its outline coloured by
//! the track's age (blue when new, yellow from `OLD_FRAMES` frames on), and the feature
//! id as text beside it. The VO's verdict shows on top: an inlier of the frame's pose is
//! filled, an outlier is drawn red and crossed out; a feature the VO did not judge
//! (initialising, lost, a new landmark, an external VO) is an outline only. Pixels are
//! image coordinates of the distorted image (the tracker's measurements), px; a feature
//! without a finite pixel there (a live feature given as a position, or not seen by cam1)
//! is left out.

use crate::perception::tracker::TrackedFeature;
use crate::record::messages::{
    CircleAnnotation, Color, ImageAnnotations, Point2, PointsAnnotation, TextAnnotation,
    points_annotation, timestamp,
};

/// A track this many frames old or more has the oldest colour (2 s at 20 Hz).
pub(crate) const OLD_FRAMES: u32 = 40;
/// The circle's diameter and outline thickness, px.
const DIAMETER_PX: f64 = 11.0;
const THICKNESS_PX: f64 = 2.0;
/// Half the size of an outlier's cross, px.
const CROSS_PX: f64 = 5.0;
const FONT_PX: f64 = 11.0;

const NEW: Color = rgba(0.25, 0.6, 1.0, 1.0);
const OLD: Color = rgba(1.0, 0.85, 0.1, 1.0);
const OUTLIER: Color = rgba(1.0, 0.2, 0.2, 1.0);
const TEXT: Color = rgba(1.0, 1.0, 1.0, 1.0);
const TEXT_BACKGROUND: Color = rgba(0.0, 0.0, 0.0, 0.5);

const fn rgba(r: f64, g: f64, b: f64, a: f64) -> Color {
    Color { r, g, b, a }
}

/// The outline colour of a track `age_frames` old: from [`NEW`] to [`OLD`].
pub(crate) fn age_colour(age_frames: u32) -> Color {
    let f = f64::from(age_frames.saturating_sub(1).min(OLD_FRAMES - 1)) / f64::from(OLD_FRAMES - 1);
    // Exact at both ends.
    let mix = |a: f64, b: f64| a * (1.0 - f) + b * f;
    rgba(mix(NEW.r, OLD.r), mix(NEW.g, OLD.g), mix(NEW.b, OLD.b), 1.0)
}

/// What the VO made of a feature in this frame.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Verdict {
    Inlier,
    Outlier,
    NotJudged,
}

/// The overlay of camera `camera` (0: left, 1: right) for one frame: `tracked` with the
/// VO's `matches` (id, inlier) of that frame, stamped `stamp_ns` (the image's stamp).
pub(crate) fn feature_annotations(
    stamp_ns: u64,
    camera: u8,
    tracked: &[TrackedFeature],
    matches: &[(u64, bool)],
) -> ImageAnnotations {
    let stamp = Some(timestamp(stamp_ns));
    let mut overlay = ImageAnnotations {
        timestamp: stamp,
        ..Default::default()
    };
    for feature in tracked {
        let pixel = if camera == 0 {
            Some(feature.left_px)
        } else {
            feature.right_px
        };
        let Some(px) = pixel.filter(|p| p.x.is_finite() && p.y.is_finite()) else {
            continue;
        };
        let verdict = match matches.iter().find(|(id, _)| *id == feature.id) {
            Some((_, true)) => Verdict::Inlier,
            Some((_, false)) => Verdict::Outlier,
            None => Verdict::NotJudged,
        };
        let outline = match verdict {
            Verdict::Outlier => OUTLIER,
            _ => age_colour(feature.age_frames),
        };
        let fill = match verdict {
            Verdict::Inlier => rgba(outline.r, outline.g, outline.b, 0.45),
            _ => rgba(0.0, 0.0, 0.0, 0.0),
        };
        let at = |dx: f64, dy: f64| {
            Some(Point2 {
                x: px.x + dx,
                y: px.y + dy,
            })
        };
        overlay.circles.push(CircleAnnotation {
            timestamp: stamp,
            position: at(0.0, 0.0),
            diameter: DIAMETER_PX,
            thickness: THICKNESS_PX,
            fill_color: Some(fill),
            outline_color: Some(outline),
            ..Default::default()
        });
        if verdict == Verdict::Outlier {
            let c = CROSS_PX;
            overlay.points.push(PointsAnnotation {
                timestamp: stamp,
                r#type: points_annotation::Type::LineList as i32,
                points: [(-c, -c), (c, c), (-c, c), (c, -c)]
                    .iter()
                    .filter_map(|&(dx, dy)| at(dx, dy))
                    .collect(),
                outline_color: Some(OUTLIER),
                thickness: THICKNESS_PX,
                ..Default::default()
            });
        }
        overlay.texts.push(TextAnnotation {
            timestamp: stamp,
            position: at(DIAMETER_PX * 0.6, -DIAMETER_PX * 0.6),
            text: feature.id.to_string(),
            font_size: FONT_PX,
            text_color: Some(TEXT),
            background_color: Some(TEXT_BACKGROUND),
            ..Default::default()
        });
    }
    overlay
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Vector2, Vector3};

    fn feature(id: u64, left: (f64, f64), right: Option<(f64, f64)>, age: u32) -> TrackedFeature {
        TrackedFeature {
            id,
            left_px: Vector2::new(left.0, left.1),
            right_px: right.map(|(u, v)| Vector2::new(u, v)),
            position_in_cam0_m: Vector3::new(0.0, 0.0, 2.0),
            age_frames: age,
            outlier: false,
            track_error_px: None,
        }
    }

    #[test]
    fn each_feature_is_a_circle_at_its_pixel_with_its_id_and_the_vo_verdict_shows() {
        let tracked = [
            feature(7, (100.0, 50.0), Some((90.0, 50.0)), 1),
            feature(8, (200.0, 80.0), None, 60),
            feature(9, (300.0, 120.0), Some((288.0, 120.0)), 20),
            // A live feature: a position, no pixel.
            feature(10, (f64::NAN, f64::NAN), None, 0),
        ];
        let matches = [(7, true), (9, false)];
        let left = feature_annotations(1_500_000_000, 0, &tracked, &matches);
        assert_eq!(left.timestamp, Some(timestamp(1_500_000_000)));
        assert_eq!(left.circles.len(), 3);
        assert_eq!(left.texts.len(), 3);
        let c = &left.circles[0];
        assert_eq!(c.position, Some(Point2 { x: 100.0, y: 50.0 }));
        assert_eq!(c.timestamp, left.timestamp);
        assert_eq!(left.texts[1].text, "8");
        // The inlier is filled in its age colour; the unjudged one is an outline only.
        assert_eq!(c.outline_color, Some(NEW));
        assert!(c.fill_color.unwrap().a > 0.0);
        assert_eq!(left.circles[1].outline_color, Some(OLD));
        assert_eq!(left.circles[1].fill_color.unwrap().a, 0.0);
        // The outlier is red and crossed out.
        assert_eq!(left.circles[2].outline_color, Some(OUTLIER));
        assert_eq!(left.points.len(), 1);
        assert_eq!(left.points[0].points.len(), 4);
        assert_eq!(left.points[0].points[0], Point2 { x: 295.0, y: 115.0 });

        // The right camera: the features it saw, at their right pixels.
        let right = feature_annotations(1_500_000_000, 1, &tracked, &matches);
        let at: Vec<_> = right
            .circles
            .iter()
            .map(|c| c.position.unwrap().x)
            .collect();
        assert_eq!(at, [90.0, 288.0]);
    }

    #[test]
    fn the_age_colour_runs_from_new_to_old() {
        assert_eq!(age_colour(0), NEW);
        assert_eq!(age_colour(1), NEW);
        assert_eq!(age_colour(OLD_FRAMES), OLD);
        assert_eq!(age_colour(10 * OLD_FRAMES), OLD);
        let mid = age_colour(OLD_FRAMES / 2);
        assert!(NEW.r < mid.r && mid.r < OLD.r, "{mid:?}");
    }
}
