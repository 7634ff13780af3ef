//! Decoding of ROVIO's feature cloud, `rovio/pcl` (sensor_msgs/PointCloud2), into the
//! [`FeatureCloud`] the bridge hands on. Pure: a message in, features out. Builds on
//! `messages` (the generated type, the stamp conversion); `messages` never imports this.
//!
//! ROVIO (`RovioNode.hpp`) publishes one point per filter slot (width = its maximum feature
//! count, 25 by default, height 1) with 18 fields of 4 bytes in this order:
//! `id camId` (INT32), `rgb status` (UINT32), `x y z b_x b_y b_z d c_00 c_01 c_02 c_11 c_12 c_22
//! c_d` (FLOAT32); point_step 72, little-endian. An empty slot has `id = −1` and the NaN bit
//! pattern in *every* other field, the integer ones included, so nothing of a slot is read
//! before its id is known to be ≥ 0.
//!
//! Frames and units: `x y z` is the landmark in the IMU frame (m), `b_x b_y b_z` the unit
//! bearing in the frame of camera `camId`, `d` the distance along it (m), so the feature in
//! the camera frame is `d · b`. `c_ij` is the upper triangle of the landmark's covariance in
//! the IMU frame (m²), `c_d` the variance of `d` (m²). `status` is camera 0's tracking status.
//!
//! Invariant: fields are looked up by name, never by position; datatype, count, endianness,
//! point_step, row_step and width × height are honoured and checked, so a reordered or padded
//! cloud decodes the same, and a malformed one is an error naming the field — never a panic.

use nalgebra::{Matrix3, Unit, UnitVector3, Vector3};

use super::error::MessageError;
use super::generated::sensor_msgs;
use super::messages::stamp_ns;

/// sensor_msgs/PointField datatypes.
const INT8: u8 = 1;
const UINT8: u8 = 2;
const INT16: u8 = 3;
const UINT16: u8 = 4;
const INT32: u8 = 5;
const UINT32: u8 = 6;
const FLOAT32: u8 = 7;
const FLOAT64: u8 = 8;

fn datatype_name(datatype: u8) -> String {
    match datatype {
        INT8 => "INT8".into(),
        UINT8 => "UINT8".into(),
        INT16 => "INT16".into(),
        UINT16 => "UINT16".into(),
        INT32 => "INT32".into(),
        UINT32 => "UINT32".into(),
        FLOAT32 => "FLOAT32".into(),
        FLOAT64 => "FLOAT64".into(),
        other => format!("datatype {other}"),
    }
}

/// How far a bearing's norm may be from 1 (ROVIO writes a unit vector as float32).
const BEARING_NORM_TOLERANCE: f64 = 1e-3;

/// ROVIO's `TrackingStatus` of a feature in camera 0 (`FeatureStatistics.hpp`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RovioStatus {
    Unknown,
    NotInFrame,
    FailedAlignment,
    FailedTracking,
    Tracked,
    /// A value ROVIO does not define (a newer ROVIO, or another publisher).
    Other(u32),
}

impl RovioStatus {
    pub(crate) fn from_code(code: u32) -> RovioStatus {
        match code {
            0 => RovioStatus::Unknown,
            1 => RovioStatus::NotInFrame,
            2 => RovioStatus::FailedAlignment,
            3 => RovioStatus::FailedTracking,
            4 => RovioStatus::Tracked,
            other => RovioStatus::Other(other),
        }
    }

    pub fn code(self) -> u32 {
        match self {
            RovioStatus::Unknown => 0,
            RovioStatus::NotInFrame => 1,
            RovioStatus::FailedAlignment => 2,
            RovioStatus::FailedTracking => 3,
            RovioStatus::Tracked => 4,
            RovioStatus::Other(code) => code,
        }
    }
}

/// One valid ROVIO feature.
#[derive(Clone, Debug, PartialEq)]
pub struct RovioFeature {
    /// ROVIO's feature index, stable while the feature is tracked.
    pub id: u64,
    /// The camera whose frame the bearing is in (0 or 1 on a stereo rig).
    pub camera: u32,
    pub status: RovioStatus,
    /// Unit bearing in the camera frame (normalised after the float32 round trip).
    pub bearing_in_camera: UnitVector3<f64>,
    /// Distance along the bearing, m.
    pub distance_m: f64,
    /// `distance_m · bearing_in_camera`, m.
    pub feature_in_camera_m: Vector3<f64>,
    /// The landmark in the IMU frame, m (ROVIO's `x y z`).
    pub feature_in_imu_m: Vector3<f64>,
    /// Covariance of `feature_in_imu_m`, m², when the cloud carries `c_00 … c_22`.
    pub covariance_in_imu_m2: Option<Matrix3<f64>>,
    /// Variance of `distance_m`, m², when the cloud carries `c_d`.
    pub distance_variance_m2: Option<f64>,
}

/// The result of decoding one cloud.
#[derive(Clone, Debug, PartialEq)]
pub struct DecodedCloud {
    /// Valid features in slot order.
    pub features: Vec<RovioFeature>,
    /// width × height.
    pub slots: usize,
    /// Slots with id < 0 (ROVIO's empty slots).
    pub empty_slots: usize,
    /// Slots with an id ≥ 0 but NaN / infinite values, a negative camera or distance, or a
    /// bearing that is not a unit vector: skipped.
    pub invalid_slots: usize,
}

/// ROVIO's tracked features at one filter update (`rovio/pcl`), valid slots only.
#[derive(Clone, Debug, PartialEq)]
pub struct FeatureCloud {
    pub ros_stamp_ns: u64,
    pub received_ns: u64,
    pub features: Vec<RovioFeature>,
    /// Slots of the cloud (ROVIO: its maximum feature count, 25 by default).
    pub slots: usize,
    /// Empty slots (id < 0).
    pub empty_slots: usize,
    /// Slots with an id ≥ 0 but NaN / infinite or degenerate values, skipped.
    pub invalid_slots: usize,
}

impl FeatureCloud {
    pub(crate) fn from_ros(
        msg: &sensor_msgs::PointCloud2,
        received_ns: u64,
    ) -> Result<FeatureCloud, MessageError> {
        let ros_stamp_ns = stamp_ns(&msg.header.stamp)?;
        let decoded = decode_rovio_cloud(msg)?;
        Ok(FeatureCloud {
            ros_stamp_ns,
            received_ns,
            features: decoded.features,
            slots: decoded.slots,
            empty_slots: decoded.empty_slots,
            invalid_slots: decoded.invalid_slots,
        })
    }
}

#[derive(Clone, Copy, Debug)]
struct Field {
    offset: usize,
    datatype: u8,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Kind {
    Integer,
    Float,
}

fn lookup(
    cloud: &sensor_msgs::PointCloud2,
    name: &'static str,
    kind: Kind,
) -> Result<Option<Field>, MessageError> {
    let Some(field) = cloud.fields.iter().find(|f| f.name == name) else {
        return Ok(None);
    };
    let (size, accepted): (u32, bool) = match (kind, field.datatype) {
        (Kind::Integer, INT32 | UINT32) => (4, true),
        (Kind::Float, FLOAT32) => (4, true),
        (Kind::Float, FLOAT64) => (8, true),
        _ => (0, false),
    };
    if !accepted {
        return Err(MessageError::FieldType {
            field: name,
            expected: match kind {
                Kind::Integer => "INT32 or UINT32",
                Kind::Float => "FLOAT32 or FLOAT64",
            },
            found: datatype_name(field.datatype),
        });
    }
    if field.count != 1 {
        return Err(MessageError::FieldCount {
            field: name,
            count: field.count,
        });
    }
    if u64::from(field.offset) + u64::from(size) > u64::from(cloud.point_step) {
        return Err(MessageError::FieldOutside {
            field: name,
            offset: field.offset,
            point_step: cloud.point_step,
        });
    }
    Ok(Some(Field {
        offset: field.offset as usize,
        datatype: field.datatype,
    }))
}

fn required(
    cloud: &sensor_msgs::PointCloud2,
    name: &'static str,
    kind: Kind,
) -> Result<Field, MessageError> {
    lookup(cloud, name, kind)?.ok_or(MessageError::FieldMissing { field: name })
}

/// Reads fields out of one point's bytes. `lookup` checked that every field fits in
/// point_step, and `decode_rovio_cloud` that every point has point_step bytes.
struct Point<'a> {
    bytes: &'a [u8],
    big_endian: bool,
}

impl Point<'_> {
    fn four(&self, offset: usize) -> [u8; 4] {
        let mut out = [0u8; 4];
        out.copy_from_slice(&self.bytes[offset..offset + 4]);
        out
    }

    fn integer(&self, field: Field) -> i64 {
        let b = self.four(field.offset);
        match (field.datatype, self.big_endian) {
            (INT32, false) => i64::from(i32::from_le_bytes(b)),
            (INT32, true) => i64::from(i32::from_be_bytes(b)),
            (_, false) => i64::from(u32::from_le_bytes(b)),
            (_, true) => i64::from(u32::from_be_bytes(b)),
        }
    }

    fn float(&self, field: Field) -> f64 {
        if field.datatype == FLOAT64 {
            let mut b = [0u8; 8];
            b.copy_from_slice(&self.bytes[field.offset..field.offset + 8]);
            if self.big_endian {
                f64::from_be_bytes(b)
            } else {
                f64::from_le_bytes(b)
            }
        } else {
            let b = self.four(field.offset);
            f64::from(if self.big_endian {
                f32::from_be_bytes(b)
            } else {
                f32::from_le_bytes(b)
            })
        }
    }
}

struct Layout {
    id: Field,
    camera: Field,
    status: Field,
    imu: [Field; 3],
    bearing: [Field; 3],
    distance: Field,
    covariance: Option<[Field; 6]>,
    distance_variance: Option<Field>,
}

fn layout(cloud: &sensor_msgs::PointCloud2) -> Result<Layout, MessageError> {
    let float = |name| required(cloud, name, Kind::Float);
    let covariance_names = ["c_00", "c_01", "c_02", "c_11", "c_12", "c_22"];
    let mut covariance = Vec::with_capacity(6);
    for name in covariance_names {
        if let Some(field) = lookup(cloud, name, Kind::Float)? {
            covariance.push(field);
        }
    }
    // All six or none: a partial covariance is a layout error, not "no covariance".
    let covariance = match covariance.len() {
        0 => None,
        6 => Some([
            covariance[0],
            covariance[1],
            covariance[2],
            covariance[3],
            covariance[4],
            covariance[5],
        ]),
        _ => {
            let missing = covariance_names
                .into_iter()
                .find(|name| !cloud.fields.iter().any(|f| f.name == *name))
                .unwrap_or("c_00");
            return Err(MessageError::FieldMissing { field: missing });
        }
    };
    Ok(Layout {
        id: required(cloud, "id", Kind::Integer)?,
        camera: required(cloud, "camId", Kind::Integer)?,
        status: required(cloud, "status", Kind::Integer)?,
        imu: [float("x")?, float("y")?, float("z")?],
        bearing: [float("b_x")?, float("b_y")?, float("b_z")?],
        distance: float("d")?,
        covariance,
        distance_variance: lookup(cloud, "c_d", Kind::Float)?,
    })
}

/// Decodes a ROVIO feature cloud. Errors concern the whole cloud (layout, missing or
/// mistyped fields, short data); a bad slot is only counted.
pub fn decode_rovio_cloud(cloud: &sensor_msgs::PointCloud2) -> Result<DecodedCloud, MessageError> {
    let layout = layout(cloud)?;
    if cloud.point_step == 0 {
        return Err(MessageError::Layout {
            reason: "point_step is 0".into(),
        });
    }
    let point_step = u64::from(cloud.point_step);
    let row_bytes = u64::from(cloud.width) * point_step;
    if u64::from(cloud.row_step) < row_bytes {
        return Err(MessageError::Layout {
            reason: format!(
                "row_step {} < width {} × point_step {}",
                cloud.row_step, cloud.width, cloud.point_step
            ),
        });
    }
    let slots = u64::from(cloud.width) * u64::from(cloud.height);
    // The last row needs only width × point_step bytes, not row_step.
    let needed = if slots == 0 {
        0
    } else {
        (u64::from(cloud.height) - 1) * u64::from(cloud.row_step) + row_bytes
    };
    if (cloud.data.len() as u64) < needed {
        return Err(MessageError::ShortData {
            needed,
            found: cloud.data.len(),
        });
    }
    // `needed` ≤ data.len(), so every offset below fits in usize and in the data.
    let mut out = DecodedCloud {
        features: Vec::with_capacity(slots as usize),
        slots: slots as usize,
        empty_slots: 0,
        invalid_slots: 0,
    };
    if slots == 0 {
        // A cloud of zero width and 2³² − 1 rows has no slot: nothing to walk (the loop
        // below would count through every empty row).
        return Ok(out);
    }
    let big_endian = cloud.is_bigendian;
    for row in 0..cloud.height as usize {
        for column in 0..cloud.width as usize {
            let start = row * cloud.row_step as usize + column * cloud.point_step as usize;
            let point = Point {
                bytes: &cloud.data[start..start + cloud.point_step as usize],
                big_endian,
            };
            match decode_slot(&point, &layout) {
                Slot::Empty => out.empty_slots += 1,
                Slot::Invalid => out.invalid_slots += 1,
                Slot::Feature(feature) => out.features.push(*feature),
            }
        }
    }
    Ok(out)
}

enum Slot {
    Empty,
    Invalid,
    Feature(Box<RovioFeature>),
}

fn decode_slot(point: &Point<'_>, layout: &Layout) -> Slot {
    let id = point.integer(layout.id);
    if id < 0 {
        return Slot::Empty;
    }
    let camera = point.integer(layout.camera);
    let Ok(camera) = u32::try_from(camera) else {
        return Slot::Invalid;
    };
    let status = point.integer(layout.status);
    let vector = |fields: &[Field; 3]| {
        Vector3::new(
            point.float(fields[0]),
            point.float(fields[1]),
            point.float(fields[2]),
        )
    };
    let feature_in_imu_m = vector(&layout.imu);
    let bearing = vector(&layout.bearing);
    let distance_m = point.float(layout.distance);
    let all_finite = feature_in_imu_m
        .iter()
        .chain(bearing.iter())
        .all(|x| x.is_finite())
        && distance_m.is_finite();
    if !all_finite || distance_m < 0.0 || (bearing.norm() - 1.0).abs() > BEARING_NORM_TOLERANCE {
        return Slot::Invalid;
    }
    let bearing_in_camera = Unit::new_normalize(bearing);
    let covariance_in_imu_m2 = layout.covariance.map(|c| {
        let v = c.map(|field| point.float(field));
        Matrix3::new(v[0], v[1], v[2], v[1], v[3], v[4], v[2], v[4], v[5])
    });
    Slot::Feature(Box::new(RovioFeature {
        id: id as u64,
        camera,
        status: RovioStatus::from_code(u32::try_from(status).unwrap_or(u32::MAX)),
        feature_in_camera_m: bearing_in_camera.into_inner() * distance_m,
        bearing_in_camera,
        distance_m,
        feature_in_imu_m,
        covariance_in_imu_m2,
        distance_variance_m2: layout.distance_variance.map(|f| point.float(f)),
    }))
}

/// Builds clouds in ROVIO's exact layout, for tests here, in `bridge` and in gaze's tests.
pub mod encode {
    use super::*;

    /// ROVIO's field names, in its order.
    pub const ROVIO_FIELDS: [&str; 18] = [
        "id", "camId", "rgb", "status", "x", "y", "z", "b_x", "b_y", "b_z", "d", "c_00", "c_01",
        "c_02", "c_11", "c_12", "c_22", "c_d",
    ];

    /// ROVIO's datatype of each field of [`ROVIO_FIELDS`].
    pub(crate) fn rovio_datatype(name: &str) -> u8 {
        match name {
            "id" | "camId" => INT32,
            "rgb" | "status" => UINT32,
            _ => FLOAT32,
        }
    }

    /// One slot to encode: None is an empty slot (id −1, NaN elsewhere, as ROVIO writes it).
    #[derive(Clone, Debug, PartialEq)]
    pub struct SlotValues {
        pub id: i32,
        pub camera: i32,
        pub status: u32,
        pub feature_in_imu_m: [f32; 3],
        pub bearing_in_camera: [f32; 3],
        pub distance_m: f32,
        /// c_00 c_01 c_02 c_11 c_12 c_22 c_d.
        pub covariance: [f32; 7],
    }

    /// How to lay the fields out: ROVIO's order and packing is `order = 0..18`, no padding,
    /// little-endian.
    #[derive(Clone, Debug)]
    pub struct Packing {
        pub order: Vec<usize>,
        /// Bytes of padding before each field (in `order`), and at the end of a point.
        pub padding: Vec<usize>,
        pub tail_padding: usize,
        pub row_padding: usize,
        pub big_endian: bool,
    }

    impl Packing {
        pub fn rovio() -> Packing {
            Packing {
                order: (0..ROVIO_FIELDS.len()).collect(),
                padding: vec![0; ROVIO_FIELDS.len()],
                tail_padding: 0,
                row_padding: 0,
                big_endian: false,
            }
        }
    }

    /// Encodes `slots` as one row (height 1, width = slots.len()).
    pub fn cloud(slots: &[Option<SlotValues>], packing: &Packing) -> sensor_msgs::PointCloud2 {
        let mut fields = Vec::new();
        let mut offsets = [0usize; 18];
        let mut at = 0usize;
        for (k, &index) in packing.order.iter().enumerate() {
            at += packing.padding.get(k).copied().unwrap_or(0);
            offsets[index] = at;
            fields.push(sensor_msgs::PointField {
                name: ROVIO_FIELDS[index].to_string(),
                offset: at as u32,
                datatype: rovio_datatype(ROVIO_FIELDS[index]),
                count: 1,
            });
            at += 4;
        }
        let point_step = at + packing.tail_padding;
        let row_step = point_step * slots.len() + packing.row_padding;
        let mut data = vec![0xA5u8; row_step];
        for (s, slot) in slots.iter().enumerate() {
            let base = s * point_step;
            let mut put = |index: usize, bytes: [u8; 4]| {
                let o = base + offsets[index];
                data[o..o + 4].copy_from_slice(&bytes);
            };
            let word_u = |v: u32| {
                if packing.big_endian {
                    v.to_be_bytes()
                } else {
                    v.to_le_bytes()
                }
            };
            let word_f = |v: f32| word_u(v.to_bits());
            match slot {
                None => {
                    put(0, word_u((-1i32) as u32));
                    for index in 1..18 {
                        put(index, word_f(f32::NAN));
                    }
                }
                Some(v) => {
                    put(0, word_u(v.id as u32));
                    put(1, word_u(v.camera as u32));
                    put(2, word_u(0x00ff_ffff));
                    put(3, word_u(v.status));
                    for i in 0..3 {
                        put(4 + i, word_f(v.feature_in_imu_m[i]));
                        put(7 + i, word_f(v.bearing_in_camera[i]));
                    }
                    put(10, word_f(v.distance_m));
                    for i in 0..7 {
                        put(11 + i, word_f(v.covariance[i]));
                    }
                }
            }
        }
        sensor_msgs::PointCloud2 {
            height: 1,
            width: slots.len() as u32,
            fields,
            is_bigendian: packing.big_endian,
            point_step: point_step as u32,
            row_step: row_step as u32,
            data,
            is_dense: false,
            ..Default::default()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::encode::*;
    use super::*;
    use proptest::prelude::*;

    fn slot(id: i32, camera: i32, bearing: [f32; 3], d: f32) -> SlotValues {
        let n = (bearing.iter().map(|b| b * b).sum::<f32>()).sqrt();
        SlotValues {
            id,
            camera,
            status: 4,
            feature_in_imu_m: [0.1 * id as f32, -0.2, 1.5],
            bearing_in_camera: bearing.map(|b| b / n),
            distance_m: d,
            covariance: [0.01, 0.001, 0.002, 0.02, 0.003, 0.03, 0.04],
        }
    }

    fn rovio_like() -> Vec<Option<SlotValues>> {
        (0..25)
            .map(|s| {
                (s % 4 != 3).then(|| {
                    slot(
                        100 + s,
                        s % 2,
                        [0.1 * s as f32, -0.05, 1.0],
                        2.0 + s as f32 * 0.1,
                    )
                })
            })
            .collect()
    }

    #[test]
    fn rovio_layout_decodes_ids_bearings_and_positions() {
        let cloud = cloud(&rovio_like(), &Packing::rovio());
        assert_eq!(cloud.point_step, 72);
        assert_eq!(cloud.row_step, 72 * 25);
        assert_eq!(cloud.fields[3].datatype, UINT32);
        let decoded = decode_rovio_cloud(&cloud).expect("decodes");
        assert_eq!(decoded.slots, 25);
        assert_eq!(decoded.empty_slots, 6);
        assert_eq!(decoded.invalid_slots, 0);
        assert_eq!(decoded.features.len(), 19);
        let f = &decoded.features[1];
        assert_eq!((f.id, f.camera, f.status), (101, 1, RovioStatus::Tracked));
        let d = 2.0f32 + 0.1;
        assert!((f.distance_m - f64::from(d)).abs() < 1e-12);
        let b = f.bearing_in_camera.into_inner();
        assert!((f.feature_in_camera_m - b * f64::from(d)).norm() < 1e-12);
        assert!((b - Vector3::new(0.1, -0.05, 1.0).normalize()).norm() < 1e-6);
        assert!((f.feature_in_imu_m - Vector3::new(0.1 * 101.0, -0.2, 1.5)).norm() < 1e-5);
        let c = f.covariance_in_imu_m2.expect("covariance");
        assert_eq!(c, c.transpose());
        assert!((c[(1, 2)] - 0.003).abs() < 1e-9);
        assert!((f.distance_variance_m2.expect("c_d") - 0.04).abs() < 1e-9);
    }

    #[test]
    fn a_cloud_without_slots_is_empty_however_many_rows_it_claims() {
        for (width, height) in [(0, u32::MAX), (0, 0)] {
            let mut c = cloud(&rovio_like(), &Packing::rovio());
            (c.width, c.height) = (width, height);
            let decoded = decode_rovio_cloud(&c).expect("no slot, no data needed");
            assert_eq!((decoded.slots, decoded.features.len()), (0, 0));
        }
    }

    #[test]
    fn empty_slots_with_nan_integers_are_skipped_not_invalid() {
        // ROVIO writes the NaN pattern into camId/rgb/status of empty slots too.
        let decoded = decode_rovio_cloud(&cloud(&[None, None], &Packing::rovio())).expect("ok");
        assert_eq!((decoded.empty_slots, decoded.invalid_slots), (2, 0));
        assert!(decoded.features.is_empty());
    }

    #[test]
    fn nan_values_in_a_valid_slot_are_counted() {
        let mut bad = slot(7, 0, [0.0, 0.0, 1.0], 2.0);
        bad.distance_m = f32::NAN;
        let mut zero_bearing = slot(8, 0, [0.0, 0.0, 1.0], 2.0);
        zero_bearing.bearing_in_camera = [0.0; 3];
        let mut negative_camera = slot(9, 0, [0.0, 0.0, 1.0], 2.0);
        negative_camera.camera = -3;
        let slots = [
            Some(bad),
            Some(zero_bearing),
            Some(negative_camera),
            Some(slot(10, 0, [0.0, 0.0, 1.0], 1.0)),
        ];
        let decoded = decode_rovio_cloud(&cloud(&slots, &Packing::rovio())).expect("ok");
        assert_eq!(decoded.invalid_slots, 3);
        assert_eq!(decoded.features.len(), 1);
        assert_eq!(decoded.features[0].id, 10);
    }

    #[test]
    fn missing_field_is_named() {
        let mut c = cloud(&rovio_like(), &Packing::rovio());
        c.fields.retain(|f| f.name != "d");
        let e = decode_rovio_cloud(&c).unwrap_err();
        assert_eq!(e, MessageError::FieldMissing { field: "d" });
        assert_eq!(e.to_string(), "field \"d\" missing");
    }

    #[test]
    fn mistyped_field_is_named() {
        let mut c = cloud(&rovio_like(), &Packing::rovio());
        c.fields[0].datatype = FLOAT32;
        assert_eq!(
            decode_rovio_cloud(&c).unwrap_err().to_string(),
            "field \"id\" is FLOAT32, expected INT32 or UINT32"
        );
        let mut c = cloud(&rovio_like(), &Packing::rovio());
        c.fields[7].datatype = INT32;
        assert!(matches!(
            decode_rovio_cloud(&c),
            Err(MessageError::FieldType { field: "b_x", .. })
        ));
        let mut c = cloud(&rovio_like(), &Packing::rovio());
        c.fields[10].count = 3;
        assert_eq!(
            decode_rovio_cloud(&c),
            Err(MessageError::FieldCount {
                field: "d",
                count: 3
            })
        );
    }

    #[test]
    fn field_outside_the_point_is_an_error() {
        let mut c = cloud(&rovio_like(), &Packing::rovio());
        c.fields[17].offset = 70;
        assert_eq!(
            decode_rovio_cloud(&c),
            Err(MessageError::FieldOutside {
                field: "c_d",
                offset: 70,
                point_step: 72
            })
        );
    }

    #[test]
    fn short_data_and_bad_steps_are_errors() {
        let mut c = cloud(&rovio_like(), &Packing::rovio());
        c.data.truncate(72 * 25 - 1);
        assert_eq!(
            decode_rovio_cloud(&c),
            Err(MessageError::ShortData {
                needed: 1800,
                found: 1799
            })
        );
        let mut c = cloud(&rovio_like(), &Packing::rovio());
        c.row_step = 100;
        assert!(matches!(
            decode_rovio_cloud(&c),
            Err(MessageError::Layout { .. })
        ));
        let mut c = cloud(&rovio_like(), &Packing::rovio());
        c.height = 2;
        assert!(matches!(
            decode_rovio_cloud(&c),
            Err(MessageError::ShortData { .. })
        ));
        let mut c = cloud(&rovio_like(), &Packing::rovio());
        c.point_step = 0;
        c.fields.clear();
        assert!(decode_rovio_cloud(&c).is_err());
    }

    #[test]
    fn rows_are_read_at_row_step() {
        // Two rows of 3 with 8 bytes of row padding: the second row starts at row_step.
        let slots: Vec<_> = (0..6)
            .map(|i| Some(slot(i, 0, [0.0, 0.0, 1.0], 1.0 + i as f32)))
            .collect();
        let mut packing = Packing::rovio();
        packing.row_padding = 8;
        let first = cloud(&slots[..3], &packing);
        let second = cloud(&slots[3..], &packing);
        let mut c = first.clone();
        c.height = 2;
        c.data = [first.data, second.data].concat();
        c.data.truncate(c.data.len() - 8); // the last row needs no padding
        let decoded = decode_rovio_cloud(&c).expect("two rows");
        let ids: Vec<u64> = decoded.features.iter().map(|f| f.id).collect();
        assert_eq!(ids, vec![0, 1, 2, 3, 4, 5]);
        assert_eq!(decoded.features[4].distance_m, 5.0);
    }

    #[test]
    fn covariance_is_optional_but_not_partial() {
        let mut c = cloud(&rovio_like(), &Packing::rovio());
        c.fields.retain(|f| !f.name.starts_with("c_"));
        let decoded = decode_rovio_cloud(&c).expect("no covariance");
        assert!(decoded.features[0].covariance_in_imu_m2.is_none());
        let mut c = cloud(&rovio_like(), &Packing::rovio());
        c.fields.retain(|f| f.name != "c_12");
        assert_eq!(
            decode_rovio_cloud(&c),
            Err(MessageError::FieldMissing { field: "c_12" })
        );
    }

    #[test]
    fn status_codes_round_trip() {
        for code in 0..7 {
            assert_eq!(RovioStatus::from_code(code).code(), code);
        }
    }

    fn slot_strategy() -> impl Strategy<Value = Option<SlotValues>> {
        let valid = (
            0i32..10_000,
            0i32..2,
            0u32..5,
            prop::array::uniform3(-50.0f32..50.0),
            (-1.0f32..1.0, -1.0f32..1.0),
            0.05f32..100.0,
            prop::array::uniform7(-1.0f32..1.0),
        )
            .prop_map(|(id, camera, status, imu, (bx, by), d, cov)| {
                let n = (bx * bx + by * by + 1.0).sqrt();
                Some(SlotValues {
                    id,
                    camera,
                    status,
                    feature_in_imu_m: imu,
                    bearing_in_camera: [bx / n, by / n, 1.0 / n],
                    distance_m: d,
                    covariance: cov,
                })
            });
        prop_oneof![3 => valid, 1 => Just(None)]
    }

    proptest! {
        #[test]
        fn encode_decode_round_trip_any_field_order(
            slots in prop::collection::vec(slot_strategy(), 0..30),
            order in Just((0..18).collect::<Vec<usize>>()).prop_shuffle(),
            padding in prop::collection::vec(0usize..3, 18),
            tail_padding in 0usize..9,
            row_padding in 0usize..9,
            big_endian in any::<bool>(),
        ) {
            // Padding in whole words keeps ROVIO's 4-byte alignment (not required by the decoder).
            let packing = Packing {
                order,
                padding: padding.iter().map(|p| p * 4).collect(),
                tail_padding,
                row_padding,
                big_endian,
            };
            let decoded = decode_rovio_cloud(&cloud(&slots, &packing)).expect("decodes");
            let expected: Vec<&SlotValues> = slots.iter().flatten().collect();
            prop_assert_eq!(decoded.slots, slots.len());
            prop_assert_eq!(decoded.empty_slots, slots.len() - expected.len());
            prop_assert_eq!(decoded.invalid_slots, 0);
            prop_assert_eq!(decoded.features.len(), expected.len());
            for (f, v) in decoded.features.iter().zip(expected) {
                prop_assert_eq!(f.id, v.id as u64);
                prop_assert_eq!(f.camera, v.camera as u32);
                prop_assert_eq!(f.status.code(), v.status);
                prop_assert_eq!(f.distance_m, f64::from(v.distance_m));
                for i in 0..3 {
                    prop_assert_eq!(f.feature_in_imu_m[i], f64::from(v.feature_in_imu_m[i]));
                    let b = f64::from(v.bearing_in_camera[i]);
                    prop_assert!((f.bearing_in_camera[i] - b).abs() < 1e-6);
                    prop_assert!((f.feature_in_camera_m[i] - b * f64::from(v.distance_m)).abs() < 1e-4);
                }
                prop_assert_eq!(f.distance_variance_m2, Some(f64::from(v.covariance[6])));
            }
        }

        #[test]
        fn arbitrary_bytes_never_panic(
            data in prop::collection::vec(any::<u8>(), 0..400),
            width in 0u32..8,
            height in 0u32..3,
            point_step in 0u32..100,
            row_step in 0u32..800,
            offsets in prop::collection::vec(0u32..120, 18),
        ) {
            let mut c = cloud(&[], &Packing::rovio());
            for (field, offset) in c.fields.iter_mut().zip(offsets) {
                field.offset = offset;
            }
            c.width = width;
            c.height = height;
            c.point_step = point_step;
            c.row_step = row_step;
            c.data = data;
            let _ = decode_rovio_cloud(&c);
        }
    }
}
