//! The messages of a recording and their schemas (docs/architecture.md §5).
//!
//! Images, calibration, poses and transforms are Foxglove's protobuf messages (re-exported
//! from the `foxglove` crate, which also supplies their schemas as file descriptor sets).
//! Everything else is JSON with a JSON Schema derived from the Rust type by `schemars`
//! (draft 7, sub-schemas inlined: Foxglove and Python's `jsonschema` both read that).
//!
//! Units are SI and in the field names; `stamp_ns` is the run's clock (ns since the start
//! of the run, the same as the MCAP log time). JSON cannot hold NaN: fields that may be
//! unknown are `Option`s, left out of the message when absent (never `null`, which
//! Foxglove's schema reader cannot type, and never NaN).

use std::sync::OnceLock;

use nalgebra::Isometry3;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

pub use foxglove::schemas::{
    CameraCalibration, CircleAnnotation, Color, FrameTransform, FrameTransforms, ImageAnnotations,
    Point2, PointsAnnotation, Pose, PoseInFrame, PosesInFrame, Quaternion, RawImage,
    TextAnnotation, Timestamp, Vector3, points_annotation,
};

/// A schema as it goes into the file.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SchemaDef {
    pub name: String,
    pub encoding: &'static str,
    pub data: Vec<u8>,
}

/// A message type that can be written to and read from a recording.
pub trait RecordMessage: Sized {
    /// The MCAP message encoding: `json` or `protobuf`.
    const ENCODING: &'static str;
    fn schema() -> SchemaDef;
    fn encode(&self, buf: &mut Vec<u8>) -> Result<(), String>;
    fn decode(data: &[u8]) -> Result<Self, String>;
}

/// Our JSON messages: a schema name, serde and a derived JSON Schema.
pub(crate) trait JsonMessage: Serialize + for<'de> Deserialize<'de> + JsonSchema {
    /// The schema name, `gaze.<Type>`.
    const SCHEMA_NAME: &'static str;
}

impl<T: JsonMessage> RecordMessage for T {
    const ENCODING: &'static str = "json";

    fn schema() -> SchemaDef {
        SchemaDef {
            name: T::SCHEMA_NAME.to_string(),
            encoding: "jsonschema",
            data: json_schema::<T>().into_bytes(),
        }
    }

    fn encode(&self, buf: &mut Vec<u8>) -> Result<(), String> {
        serde_json::to_writer(buf, self).map_err(|e| e.to_string())
    }

    fn decode(data: &[u8]) -> Result<Self, String> {
        serde_json::from_slice(data).map_err(|e| e.to_string())
    }
}

/// The JSON Schema of `T` as text: draft 7 with every sub-schema inlined (no `$ref`), in
/// the subset Foxglove's and Lichtblick's `parseJsonSchema` accept ([`foxglove_subset`]).
pub(crate) fn json_schema<T: JsonSchema>() -> String {
    let settings = schemars::generate::SchemaSettings::draft07().with(|s| {
        s.inline_subschemas = true;
    });
    let schema = settings.into_generator().into_root_schema_for::<T>();
    let mut value = schema.to_value();
    foxglove_subset(&mut value);
    serde_json::to_string(&value).expect("a schema serialises")
}

/// Rewrites a schema into what Foxglove reads. Its `parseJsonSchema` drops a whole topic
/// ("Unsupported type") for a union type — `["number", "null"]`, which schemars writes for
/// an `Option` — and for `oneOf` of string constants, schemars' form of an enum whose
/// variants carry docs. So an optional field becomes its plain type (such fields are left
/// out of a message when absent, never `null`: `skip_serializing_if`, and out of
/// `required`), and a `oneOf` of string constants (or of enums of them) becomes
/// `"type": "string"` with `enum`, the variants' docs joined into the description. Everything else is kept as it is.
/// A string constant of an enum's schema and its variant's doc, if any.
type ConstWithDoc = (serde_json::Value, Option<serde_json::Value>);

fn foxglove_subset(schema: &mut serde_json::Value) {
    use serde_json::Value;
    let Value::Object(map) = schema else {
        return;
    };
    if let Some(Value::Array(types)) = map.get("type") {
        let kept: Vec<Value> = types.iter().filter(|t| *t != "null").cloned().collect();
        if let [only] = kept.as_slice() {
            map.insert("type".to_string(), only.clone());
        }
    }
    if let Some(Value::Array(variants)) = map.get("oneOf") {
        // Each alternative is one string constant (a variant with docs) or an `enum` of
        // them (schemars groups the variants without docs).
        let consts: Option<Vec<Vec<ConstWithDoc>>> = variants
            .iter()
            .map(|v| {
                if v.get("type").is_some_and(|t| t != "string") {
                    return None;
                }
                let doc = v.get("description").cloned();
                match (v.get("const"), v.get("enum")) {
                    (Some(c @ Value::String(_)), None) => Some(vec![(c.clone(), doc)]),
                    (None, Some(Value::Array(names))) if names.iter().all(Value::is_string) => {
                        Some(names.iter().map(|n| (n.clone(), doc.clone())).collect())
                    }
                    _ => None,
                }
            })
            .collect();
        if let Some(consts) = consts.map(|c| c.concat()) {
            let docs: Vec<String> = consts
                .iter()
                .filter_map(|(name, doc)| {
                    Some(format!("{}: {}", name.as_str()?, doc.as_ref()?.as_str()?))
                })
                .collect();
            map.remove("oneOf");
            map.insert("type".to_string(), Value::from("string"));
            let names: Vec<Value> = consts.into_iter().map(|(name, _)| name).collect();
            map.insert("enum".to_string(), Value::Array(names));
            if !docs.is_empty() {
                let joined = docs.join("; ");
                let description = match map.get("description").and_then(Value::as_str) {
                    Some(own) => format!("{own} ({joined})"),
                    None => joined,
                };
                map.insert("description".to_string(), Value::from(description));
            }
        }
    }
    for value in map.values_mut() {
        match value {
            Value::Array(items) => items.iter_mut().for_each(foxglove_subset),
            other => foxglove_subset(other),
        }
    }
}

macro_rules! foxglove_message {
    ($($t:ty),*) => {$(
        impl RecordMessage for $t {
            const ENCODING: &'static str = "protobuf";

            fn schema() -> SchemaDef {
                let s = <$t as foxglove::Encode>::get_schema().expect("foxglove messages have schemas");
                SchemaDef { name: s.name, encoding: "protobuf", data: s.data.into_owned() }
            }

            fn encode(&self, buf: &mut Vec<u8>) -> Result<(), String> {
                if let Some(n) = foxglove::Encode::encoded_len(self) {
                    buf.reserve(n);
                }
                foxglove::Encode::encode(self, buf).map_err(|e| e.to_string())
            }

            fn decode(data: &[u8]) -> Result<Self, String> {
                <$t as foxglove::Decode>::decode(data).map_err(|e| e.to_string())
            }
        }
    )*};
}

foxglove_message!(
    RawImage,
    CameraCalibration,
    PoseInFrame,
    FrameTransforms,
    ImageAnnotations,
    PosesInFrame
);

/// A Foxglove timestamp from the run's clock. Run clocks start at zero, and 2³² s is 136
/// years, so the seconds always fit.
pub fn timestamp(stamp_ns: u64) -> Timestamp {
    debug_assert!(stamp_ns / 1_000_000_000 <= u64::from(u32::MAX));
    Timestamp::new(
        (stamp_ns / 1_000_000_000) as u32,
        (stamp_ns % 1_000_000_000) as u32,
    )
}

/// The nanoseconds a Foxglove timestamp holds (0 for none).
pub fn timestamp_ns(t: Option<&Timestamp>) -> u64 {
    t.map_or(0, |t| {
        u64::from(t.sec()) * 1_000_000_000 + u64::from(t.nsec())
    })
}

/// Nanoseconds of the run's clock from seconds (rounded to the nearest ns).
pub fn stamp_ns(t_s: f64) -> u64 {
    (t_s * 1e9).round().max(0.0) as u64
}

/// A Foxglove transform: the child's pose in the parent (`parent_from_child`).
pub fn frame_transform(
    stamp: u64,
    parent: &str,
    child: &str,
    parent_from_child: &Isometry3<f64>,
) -> FrameTransform {
    let mut transform = FrameTransform {
        parent_frame_id: parent.to_string(),
        child_frame_id: child.to_string(),
        ..FrameTransform::default()
    };
    set_frame_transform(&mut transform, stamp, parent_from_child);
    transform
}

/// Sets the stamp and pose of `transform`, as [`frame_transform`] makes them, and keeps its
/// frame names: a recorder that writes the same transforms at every state step reuses the
/// message instead of allocating its names again (twelve strings per `/tf` of the rail).
pub fn set_frame_transform(
    transform: &mut FrameTransform,
    stamp: u64,
    parent_from_child: &Isometry3<f64>,
) {
    let t = parent_from_child.translation.vector;
    let r = parent_from_child.rotation;
    transform.timestamp = Some(timestamp(stamp));
    transform.translation = Some(Vector3 {
        x: t.x,
        y: t.y,
        z: t.z,
    });
    transform.rotation = Some(Quaternion {
        x: r.i,
        y: r.j,
        z: r.k,
        w: r.w,
    });
}

/// A Foxglove pose of `pose` in `frame`.
pub fn pose_in_frame(t: u64, frame: &str, pose: &Isometry3<f64>) -> PoseInFrame {
    let mut message = PoseInFrame {
        frame_id: frame.into(),
        ..PoseInFrame::default()
    };
    set_pose_in_frame(&mut message, t, pose);
    message
}

/// Sets the stamp and pose of `message`, as [`pose_in_frame`] makes them, and keeps its
/// frame (for a message reused from step to step, as [`set_frame_transform`]).
pub fn set_pose_in_frame(message: &mut PoseInFrame, t: u64, pose: &Isometry3<f64>) {
    let (p, q) = (pose.translation.vector, pose.rotation);
    message.timestamp = Some(timestamp(t));
    message.pose = Some(Pose {
        position: Some(Vector3 {
            x: p.x,
            y: p.y,
            z: p.z,
        }),
        orientation: Some(Quaternion {
            x: q.i,
            y: q.j,
            z: q.k,
            w: q.w,
        }),
    });
}

/// The pose a Foxglove pose message holds (`frame_from_body`), or `None` if a part is
/// missing or the quaternion is not finite and non-zero.
pub fn isometry_from_pose(pose: &PoseInFrame) -> Option<Isometry3<f64>> {
    let p = pose.pose.as_ref()?;
    let (t, q) = (p.position.as_ref()?, p.orientation.as_ref()?);
    let q = nalgebra::Quaternion::new(q.w, q.x, q.y, q.z);
    let finite = [t.x, t.y, t.z, q.w, q.i, q.j, q.k]
        .iter()
        .all(|v| v.is_finite());
    (finite && q.norm() > 0.0).then(|| {
        Isometry3::from_parts(
            nalgebra::Translation3::new(t.x, t.y, t.z),
            nalgebra::UnitQuaternion::from_quaternion(q),
        )
    })
}

/// A ROS-style time: seconds and nanoseconds.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Time {
    pub sec: u32,
    pub nsec: u32,
}

impl Time {
    /// The nanoseconds it holds.
    pub fn ns(&self) -> u64 {
        u64::from(self.sec) * 1_000_000_000 + u64::from(self.nsec)
    }

    pub(crate) fn from_ns(stamp_ns: u64) -> Self {
        let t = timestamp(stamp_ns);
        Time {
            sec: t.sec(),
            nsec: t.nsec(),
        }
    }
}

/// `std_msgs/Header`.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Header {
    pub stamp: Time,
    pub frame_id: String,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Xyz {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Xyzw {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

/// A value per pan-tilt joint.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct PanTiltValue {
    pub pan: f64,
    pub tilt: f64,
}

/// `/imu0`: the fields of `sensor_msgs/Imu`. Angular velocity in rad/s, linear acceleration
/// (specific force) in m/s², both in the `imu0` frame. `orientation_covariance[0] = -1`
/// says that the orientation is not estimated (the ROS convention).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Imu {
    pub header: Header,
    pub orientation: Xyzw,
    pub orientation_covariance: [f64; 9],
    pub angular_velocity: Xyz,
    pub angular_velocity_covariance: [f64; 9],
    pub linear_acceleration: Xyz,
    pub linear_acceleration_covariance: [f64; 9],
}

impl Imu {
    /// A sample of angular velocity (rad/s) and specific force (m/s²) in `imu0`, stamped
    /// `stamp_ns`; no orientation (covariance −1, as sensor_msgs/Imu marks it).
    pub fn sample(
        stamp_ns: u64,
        angular_velocity_rad_s: &nalgebra::Vector3<f64>,
        linear_acceleration_m_s2: &nalgebra::Vector3<f64>,
    ) -> Imu {
        let mut imu = Imu {
            header: Header {
                stamp: Time::default(),
                frame_id: "imu0".into(),
            },
            orientation: Xyzw {
                w: 1.0,
                ..Default::default()
            },
            orientation_covariance: [-1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
            angular_velocity: Xyz::default(),
            angular_velocity_covariance: [0.0; 9],
            linear_acceleration: Xyz::default(),
            linear_acceleration_covariance: [0.0; 9],
        };
        imu.set_sample(stamp_ns, angular_velocity_rad_s, linear_acceleration_m_s2);
        imu
    }

    /// Makes this message the sample [`Imu::sample`] makes of the same values, keeping the
    /// rest (a recorder reuses one message for its 200 Hz samples, and its frame name).
    pub fn set_sample(
        &mut self,
        stamp_ns: u64,
        angular_velocity_rad_s: &nalgebra::Vector3<f64>,
        linear_acceleration_m_s2: &nalgebra::Vector3<f64>,
    ) {
        let (w, a) = (angular_velocity_rad_s, linear_acceleration_m_s2);
        self.header.stamp = Time::from_ns(stamp_ns);
        self.angular_velocity = Xyz {
            x: w.x,
            y: w.y,
            z: w.z,
        };
        self.linear_acceleration = Xyz {
            x: a.x,
            y: a.y,
            z: a.z,
        };
    }
}

impl JsonMessage for Imu {
    const SCHEMA_NAME: &'static str = "gaze.Imu";
}

/// `/servo/{pan,tilt,belt}`: the fields of `dynamixel_msgs/JointState` (name, motor id,
/// temperature, goal, present, error, velocity, load, moving) plus the hardware error
/// status and the input voltage. Positions are joint angles in radians (for the belt: the
/// multi-turn pulley angle); `present_position_ticks` is the raw multi-turn encoder count
/// that the ground truth is computed from.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct ServoStatus {
    pub stamp_ns: u64,
    pub name: String,
    pub motor_id: u8,
    pub temperature_c: f64,
    /// Goal position (position mode); absent in velocity mode.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub goal_position_rad: Option<f64>,
    /// Goal velocity (velocity mode); absent in position mode.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub goal_velocity_rad_s: Option<f64>,
    pub present_position_rad: f64,
    pub present_position_ticks: i64,
    /// Goal minus present (position mode), or goal minus present velocity (velocity mode).
    pub error: f64,
    pub velocity_rad_s: f64,
    /// Load as a fraction of the maximum torque, −1 … 1.
    pub load: f64,
    pub moving: bool,
    /// The Dynamixel Hardware Error Status byte (0: no error).
    pub hardware_error_status: u8,
    pub input_voltage_v: f64,
}

impl JsonMessage for ServoStatus {
    const SCHEMA_NAME: &'static str = "gaze.ServoStatus";
}

/// One feature at a perception sample, as the gaze controller saw it.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct FeatureRecord {
    pub id: u64,
    pub position_in_camera_m: [f64; 3],
    pub distance_m: f64,
    /// ε_x, ε_y of report eq. 3.10.
    pub error_rad: [f64; 2],
    pub age_s: f64,
    pub alpha: f64,
    pub beta: [f64; 2],
    pub gamma: f64,
    pub delta: f64,
    /// Inside the camera's field of view (v_f of eq. 4.1).
    pub visible: bool,
    /// Pulled on the camera (visible, or the field of view is not used).
    pub active: bool,
    /// Torque of this feature about the camera x and y axes, N·m.
    pub torque_n_m: [f64; 2],
    /// Simulation truth: how far the track lies from the true reprojection of the surface
    /// point it started on, px.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub track_error_px: Option<f64>,
}

/// `/gaze/features`: the features at one perception sample (those that acted on the
/// camera or were visible; features behind or far outside the view are left out).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Features {
    pub stamp_ns: u64,
    pub frame_id: String,
    /// Features in the scene or tracker at this sample (recorded or not).
    pub total: usize,
    pub features: Vec<FeatureRecord>,
}

impl JsonMessage for Features {
    const SCHEMA_NAME: &'static str = "gaze.Features";
}

/// `/gaze/state`: the virtual model after an integration step.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct GazeState {
    pub stamp_ns: u64,
    pub gaze_on: bool,
    /// Virtual joint angles, rates and accelerations.
    pub angle_rad: PanTiltValue,
    pub rate_rad_s: PanTiltValue,
    pub acceleration_rad_s2: PanTiltValue,
    /// What goes to the servos (the virtual angles inside the joint limits).
    pub setpoint_rad: PanTiltValue,
    /// Spring torque applied to the virtual body (after hold and delay), camera x and y.
    pub applied_torque_n_m: [f64; 2],
    /// Spring torque of the last perception sample (before delay).
    pub sampled_torque_n_m: [f64; 2],
    /// S of report eq. 4.1 at the last perception sample.
    pub score: f64,
    pub visible: usize,
}

impl JsonMessage for GazeState {
    const SCHEMA_NAME: &'static str = "gaze.GazeState";
}

/// `/study/base`: the base motion of a chapter-4 study.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct StudyBase {
    pub stamp_ns: u64,
    pub position_m: [f64; 3],
    /// Distance along the stroke, m.
    pub stroke_m: f64,
    pub moving: bool,
    /// The sweep's base speed; absent for a static base.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub speed_m_s: Option<f64>,
}

impl JsonMessage for StudyBase {
    const SCHEMA_NAME: &'static str = "gaze.StudyBase";
}

/// `/rail/command`: what the belt is told and where the profile says the base is.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct RailCommand {
    pub stamp_ns: u64,
    pub velocity_m_s: f64,
    pub position_m: f64,
    /// Profile phase (`rig::rail::Phase::as_str`): `waiting`, `accelerate`, `cruise`,
    /// `decelerate`, `dwell`, `done`.
    pub phase: String,
}

impl JsonMessage for RailCommand {
    const SCHEMA_NAME: &'static str = "gaze.RailCommand";
}

/// `/vo/status`: the estimator's tracking state.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct VoStatus {
    pub stamp_ns: u64,
    /// `initialising`, `tracking` or `lost`.
    pub state: String,
    pub tracked: usize,
    pub inliers: usize,
    /// RMS reprojection error of the inliers, px; absent when nothing was estimated.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reprojection_rms_px: Option<f64>,
    /// Distance from the VO's camera position to the true one, m: in simulation only,
    /// where the rig's pose is the truth (absent on hardware, whose ground truth is the
    /// belt servo's, for `gaze analyze`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub position_error_m: Option<f64>,
}

impl JsonMessage for VoStatus {
    const SCHEMA_NAME: &'static str = "gaze.VoStatus";
}

/// What an `/events` entry is about.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum EventKind {
    RunStarted,
    RunFinished,
    Phase,
    Fault,
    TrackingLost,
    TrackingRegained,
    /// Images dropped because the disk could not keep up; `count` is the total so far.
    ImagesDropped,
    /// The state queue was full and the control loop had to wait for the disk.
    WriterStalled,
    /// A live perception stream went silent (the gaze holds, or the run stops).
    PerceptionStale,
    /// The silent stream is back.
    PerceptionResumed,
    /// Live messages lost on the way (lagged behind, or undecodable); `count` is how many.
    MessagesLost,
}

/// `/events`: phases, faults, tracking lost/regained, drops.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Event {
    pub stamp_ns: u64,
    pub kind: EventKind,
    pub message: String,
    /// A count that goes with the event (dropped images so far); absent when none does.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub count: Option<u64>,
}

impl JsonMessage for Event {
    const SCHEMA_NAME: &'static str = "gaze.Event";
}

/// The schemas of every JSON message, for documentation and tests.
pub fn json_schemas() -> &'static [(&'static str, String)] {
    static SCHEMAS: OnceLock<Vec<(&'static str, String)>> = OnceLock::new();
    SCHEMAS.get_or_init(|| {
        vec![
            (Imu::SCHEMA_NAME, json_schema::<Imu>()),
            (ServoStatus::SCHEMA_NAME, json_schema::<ServoStatus>()),
            (Features::SCHEMA_NAME, json_schema::<Features>()),
            (GazeState::SCHEMA_NAME, json_schema::<GazeState>()),
            (StudyBase::SCHEMA_NAME, json_schema::<StudyBase>()),
            (RailCommand::SCHEMA_NAME, json_schema::<RailCommand>()),
            (VoStatus::SCHEMA_NAME, json_schema::<VoStatus>()),
            (Event::SCHEMA_NAME, json_schema::<Event>()),
        ]
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn json_schemas_are_self_contained_draft_7() {
        for (name, text) in json_schemas() {
            let v: serde_json::Value = serde_json::from_str(text).unwrap();
            assert_eq!(
                v["$schema"], "http://json-schema.org/draft-07/schema#",
                "{name}"
            );
            assert!(!text.contains("$ref"), "{name} has a $ref: {text}");
            assert_eq!(v["type"], "object", "{name}");
        }
    }

    /// Every keyword and type that Foxglove's `parseJsonSchema` would refuse, anywhere in
    /// the schema (module doc of [`foxglove_subset`]).
    fn foxglove_refusals(path: &str, v: &serde_json::Value, out: &mut Vec<String>) {
        use serde_json::Value;
        match v {
            Value::Object(map) => {
                for keyword in ["oneOf", "anyOf", "allOf", "not", "$ref"] {
                    if map.contains_key(keyword) {
                        out.push(format!("{path}: {keyword}"));
                    }
                }
                match map.get("type") {
                    Some(Value::String(t))
                        if ["object", "array", "string", "number", "integer", "boolean"]
                            .contains(&t.as_str()) => {}
                    None => {}
                    Some(other) => out.push(format!("{path}: type {other}")),
                }
                for (key, value) in map {
                    foxglove_refusals(&format!("{path}/{key}"), value, out);
                }
            }
            Value::Array(items) => {
                for (i, item) in items.iter().enumerate() {
                    foxglove_refusals(&format!("{path}/{i}"), item, out);
                }
            }
            _ => {}
        }
    }

    #[test]
    fn json_schemas_use_only_types_foxglove_reads() {
        for (name, text) in json_schemas() {
            let v: serde_json::Value = serde_json::from_str(text).unwrap();
            let mut refused = Vec::new();
            foxglove_refusals("", &v, &mut refused);
            assert!(refused.is_empty(), "{name}: {refused:?} in {text}");
        }
        // The enum keeps its names and its variants' docs.
        let event: serde_json::Value = serde_json::from_str(&json_schema::<Event>()).unwrap();
        let kind = &event["properties"]["kind"];
        assert_eq!(kind["type"], "string", "{kind}");
        let names = kind["enum"].as_array().expect("an enum");
        assert_eq!(names.len(), 11, "{kind}");
        assert!(names.contains(&"images_dropped".into()), "{kind}");
        let doc = kind["description"].as_str().unwrap_or_default();
        assert!(doc.contains("images_dropped: Images dropped"), "{kind}");
    }

    #[test]
    fn absent_values_are_left_out_never_null() {
        let optional = [
            (json_schema::<ServoStatus>(), "goal_position_rad", "number"),
            (
                json_schema::<ServoStatus>(),
                "goal_velocity_rad_s",
                "number",
            ),
            (json_schema::<StudyBase>(), "speed_m_s", "number"),
            (json_schema::<VoStatus>(), "reprojection_rms_px", "number"),
            (json_schema::<VoStatus>(), "position_error_m", "number"),
            (json_schema::<Event>(), "count", "integer"),
        ];
        for (text, field, kind) in &optional {
            let v: serde_json::Value = serde_json::from_str(text).unwrap();
            assert_eq!(v["properties"][field]["type"], *kind, "{field}: {text}");
            let required = v["required"].as_array().cloned().unwrap_or_default();
            assert!(
                !required.contains(&(*field).into()),
                "{field} is required: {text}"
            );
        }
        let mut texts = Vec::new();
        for message in [
            serde_json::to_string(&ServoStatus::default()).unwrap(),
            serde_json::to_string(&StudyBase::default()).unwrap(),
            serde_json::to_string(&VoStatus::default()).unwrap(),
        ] {
            assert!(!message.contains("null"), "{message}");
            texts.push(message);
        }
        let back: VoStatus = serde_json::from_str(&texts[2]).unwrap();
        assert_eq!(back.reprojection_rms_px, None);
        let event = Event {
            stamp_ns: 1,
            kind: EventKind::Phase,
            message: "cruise".into(),
            count: None,
        };
        let mut buf = Vec::new();
        event.encode(&mut buf).unwrap();
        assert!(!String::from_utf8_lossy(&buf).contains("count"));
        assert_eq!(Event::decode(&buf).unwrap(), event);
    }

    #[test]
    fn servo_status_schema_names_every_joint_state_field() {
        let v: serde_json::Value = serde_json::from_str(&json_schema::<ServoStatus>()).unwrap();
        for field in [
            "name",
            "motor_id",
            "temperature_c",
            "goal_position_rad",
            "present_position_rad",
            "error",
            "velocity_rad_s",
            "load",
            "moving",
            "hardware_error_status",
            "input_voltage_v",
        ] {
            assert!(v["properties"].get(field).is_some(), "missing {field}");
        }
    }

    #[test]
    fn json_and_protobuf_messages_round_trip() {
        let event = Event {
            stamp_ns: 12,
            kind: EventKind::ImagesDropped,
            message: "dropped".into(),
            count: Some(3),
        };
        let mut buf = Vec::new();
        event.encode(&mut buf).unwrap();
        assert!(String::from_utf8_lossy(&buf).contains("\"images_dropped\""));
        assert_eq!(Event::decode(&buf).unwrap(), event);

        let image = RawImage {
            timestamp: Some(timestamp(1_500_000_000)),
            frame_id: "cam0".into(),
            width: 4,
            height: 2,
            encoding: "mono8".into(),
            step: 4,
            data: vec![1, 2, 3, 4, 5, 6, 7, 8].into(),
        };
        let mut buf = Vec::new();
        image.encode(&mut buf).unwrap();
        let back = RawImage::decode(&buf).unwrap();
        assert_eq!(back, image);
        assert_eq!(back.timestamp.unwrap().sec(), 1);
        assert_eq!(RawImage::schema().name, "foxglove.RawImage");
    }

    #[test]
    fn poses_round_trip_and_broken_ones_are_refused() {
        let pose = Isometry3::new(
            nalgebra::Vector3::new(1.0, -2.0, 0.5),
            nalgebra::Vector3::new(0.3, 0.1, -0.7),
        );
        let mut buf = Vec::new();
        pose_in_frame(5, "world", &pose).encode(&mut buf).unwrap();
        let back = isometry_from_pose(&PoseInFrame::decode(&buf).unwrap()).unwrap();
        assert!((back.to_homogeneous() - pose.to_homogeneous()).norm() < 1e-12);
        let mut broken = pose_in_frame(5, "world", &pose);
        broken.pose.as_mut().unwrap().orientation = None;
        assert_eq!(isometry_from_pose(&broken), None);
        let mut nan = pose_in_frame(5, "world", &pose);
        nan.pose.as_mut().unwrap().position.as_mut().unwrap().x = f64::NAN;
        assert_eq!(isometry_from_pose(&nan), None);
    }

    #[test]
    fn stamps_round_to_nanoseconds() {
        assert_eq!(stamp_ns(0.05), 50_000_000);
        assert_eq!(stamp_ns(1.0 + 1e-10), 1_000_000_000);
        assert_eq!(Time::from_ns(2_000_000_007), Time { sec: 2, nsec: 7 });
    }
}
