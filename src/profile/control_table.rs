//! Servo control tables (`profiles/servos/*.toml`): for each Dynamixel model the registers
//! gaze uses — address, size, access, unit, scale, sign, initial value and accepted range —
//! parsed from raw structs (`deny_unknown_fields`) into a validated [`ControlTable`]. The
//! three shipped tables (XM430-W350, XL430-W250, MX-28(2.0)) are compiled in
//! ([`ControlTable::builtin`]), so that the emulator and the rig do not depend on the
//! working directory; they are parsed here, where the type lives, because they are part of
//! the program rather than input (a rig profile names its servos' models by key).
//!
//! Invariants of a validated table: sizes are 1, 2 or 4 bytes; registers do not overlap and
//! are sorted by address; each initial value fits its size and sign and lies in its range;
//! the registers the rig and emulator rely on (model number, torque enable, the goals and
//! the status block 122–146) exist; the Model Number register's initial value is the
//! table's model number. Values are raw register integers (`i64`); `scale` converts one raw
//! step to `unit` (e.g. 0.229 rpm, 0.087890625° = 360°/4096, 0.1 V, 2.69 mA, 0.1 %).

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use serde::Deserialize;

/// A control table that does not validate: the file, the field, the value and why. The
/// shipped tables always validate (a test says so); the messages are for whoever edits one.
#[derive(Debug, thiserror::Error)]
pub enum ControlTableError {
    #[error("{file}: {message}")]
    Parse { file: PathBuf, message: String },
    #[error("{file}: {field} = {value}: {reason}")]
    Invalid {
        file: PathBuf,
        field: String,
        value: String,
        reason: String,
    },
    #[error("{file}: {field}: {reason}")]
    Missing {
        file: PathBuf,
        field: String,
        reason: String,
    },
}

/// Validation bound to one table file, so that checks read as one line each.
struct Checker<'a> {
    file: &'a Path,
}

impl Checker<'_> {
    fn invalid(
        &self,
        field: &str,
        value: impl std::fmt::Display,
        reason: &str,
    ) -> ControlTableError {
        ControlTableError::Invalid {
            file: self.file.to_path_buf(),
            field: field.to_string(),
            value: value.to_string(),
            reason: reason.to_string(),
        }
    }

    fn missing(&self, field: &str, reason: &str) -> ControlTableError {
        ControlTableError::Missing {
            file: self.file.to_path_buf(),
            field: field.to_string(),
            reason: reason.to_string(),
        }
    }

    fn positive(&self, field: &str, v: f64) -> Result<f64, ControlTableError> {
        if v.is_finite() && v > 0.0 {
            Ok(v)
        } else {
            Err(self.invalid(field, v, "must be a positive number"))
        }
    }
}

/// Addresses below this are EEPROM: writable only with torque off.
pub const EEPROM_END: u16 = 64;

/// The registers every table must have (the rig and the emulator use them by name).
const REQUIRED: [&str; 24] = [
    "model_number",
    "firmware_version",
    "id",
    "baud_rate",
    "drive_mode",
    "operating_mode",
    "homing_offset",
    "moving_threshold",
    "velocity_limit",
    "max_position_limit",
    "min_position_limit",
    "torque_enable",
    "led",
    "status_return_level",
    "hardware_error_status",
    "goal_velocity",
    "profile_acceleration",
    "profile_velocity",
    "goal_position",
    "moving",
    "moving_status",
    "present_pwm",
    "present_velocity",
    "present_position",
];

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawTable {
    model: String,
    model_number: u16,
    firmware_version: u8,
    no_load_speed_rpm: f64,
    registers: BTreeMap<String, RawRegister>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRegister {
    address: u16,
    size: u8,
    access: String,
    #[serde(default)]
    unit: Option<String>,
    #[serde(default)]
    scale: Option<f64>,
    #[serde(default)]
    signed: bool,
    #[serde(default)]
    initial: i64,
    #[serde(default)]
    range: Option<[i64; 2]>,
}

/// Who may write a register.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub enum Access {
    Read,
    ReadWrite,
}

/// One register of a control table.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct Register {
    pub name: String,
    pub address: u16,
    /// Bytes, little-endian: 1, 2 or 4.
    pub size: u8,
    pub access: Access,
    /// The quantity of one raw step (`""` for plain numbers and bit fields).
    pub unit: String,
    /// `unit` per raw step.
    pub scale: f64,
    /// Two's complement.
    pub signed: bool,
    /// The raw value after power-on or reboot.
    pub initial: i64,
    /// Accepted raw values for writes, inclusive.
    pub range: Option<[i64; 2]>,
}

impl Register {
    /// The smallest and largest raw value the size and sign can hold.
    pub fn representable(&self) -> [i64; 2] {
        let bits = 8 * u32::from(self.size);
        if self.signed {
            [-(1i64 << (bits - 1)), (1i64 << (bits - 1)) - 1]
        } else {
            [0, (1i64 << bits) - 1]
        }
    }

    /// The register's bytes for a raw value (little-endian, truncated to the size).
    pub fn encode(&self, raw: i64) -> Vec<u8> {
        raw.to_le_bytes()[..usize::from(self.size)].to_vec()
    }

    /// The raw value of the register's bytes (sign-extended when signed). `bytes` must hold
    /// at least `size` bytes.
    pub fn decode(&self, bytes: &[u8]) -> i64 {
        let n = usize::from(self.size);
        let mut buf = [0u8; 8];
        buf[..n].copy_from_slice(&bytes[..n]);
        let unsigned = u64::from_le_bytes(buf);
        if self.signed {
            let shift = 64 - 8 * n as u32;
            ((unsigned << shift) as i64) >> shift
        } else {
            unsigned as i64
        }
    }

    /// A raw value in the register's unit.
    pub fn to_unit(&self, raw: i64) -> f64 {
        raw as f64 * self.scale
    }

    /// The addresses the register occupies.
    pub fn span(&self) -> std::ops::Range<u16> {
        self.address..self.address + u16::from(self.size)
    }
}

/// A validated control table of one servo model.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ControlTable {
    /// The file stem, as rig profiles name the model (`xm430-w350`).
    pub key: String,
    /// The model name as ROBOTIS writes it (`XM430-W350`).
    pub model: String,
    pub model_number: u16,
    pub firmware_version: u8,
    pub no_load_speed_rpm: f64,
    /// Sorted by address.
    registers: Vec<Register>,
}

/// The shipped tables, compiled in: (key, text).
const BUILTIN: [(&str, &str); 3] = [
    (
        "xm430-w350",
        include_str!("../../profiles/servos/xm430-w350.toml"),
    ),
    (
        "xl430-w250",
        include_str!("../../profiles/servos/xl430-w250.toml"),
    ),
    ("mx-28", include_str!("../../profiles/servos/mx-28.toml")),
];

impl ControlTable {
    /// The compiled-in table of a model, by key (`xm430-w350`) or model name
    /// (`XM430-W350`, `MX-28(2.0)`), ignoring case.
    pub fn builtin(name: &str) -> Option<&'static ControlTable> {
        Self::builtins()
            .iter()
            .find(|t| t.key.eq_ignore_ascii_case(name) || t.model.eq_ignore_ascii_case(name))
    }

    /// All compiled-in tables.
    pub(crate) fn builtins() -> &'static [ControlTable] {
        static TABLES: OnceLock<Vec<ControlTable>> = OnceLock::new();
        TABLES.get_or_init(|| {
            BUILTIN
                .iter()
                .map(|(key, text)| {
                    let path = format!("profiles/servos/{key}.toml");
                    parse_control_table(Path::new(&path), text)
                        .unwrap_or_else(|e| panic!("shipped control table is invalid: {e}"))
                })
                .collect()
        })
    }

    /// The keys of the compiled-in tables, for messages.
    pub fn builtin_keys() -> Vec<&'static str> {
        BUILTIN.iter().map(|(k, _)| *k).collect()
    }

    pub fn registers(&self) -> &[Register] {
        &self.registers
    }

    pub fn register(&self, name: &str) -> Option<&Register> {
        self.registers.iter().find(|r| r.name == name)
    }

    /// The register that starts at `address`.
    pub fn at(&self, address: u16) -> Option<&Register> {
        self.registers.iter().find(|r| r.address == address)
    }

    /// The register that occupies `address` (starts there or covers it).
    pub fn covering(&self, address: u16) -> Option<&Register> {
        self.registers.iter().find(|r| r.span().contains(&address))
    }

    /// One past the highest address of any register: the memory a servo holds.
    pub fn memory_len(&self) -> usize {
        self.registers
            .iter()
            .map(|r| usize::from(r.address) + usize::from(r.size))
            .max()
            .unwrap_or(0)
    }

    /// Encoder ticks per turn: 360° over one Present Position step (4096 on the X series
    /// and the MX(2.0)). The servo units of the rig, the emulator and `check-rig` all come
    /// from the table's scales through here and [`Self::velocity_unit_rpm`].
    pub fn ticks_per_rev(&self) -> f64 {
        360.0 / self.scale_of("present_position")
    }

    /// One Goal/Present Velocity step, rpm (0.229 on the X series and the MX(2.0)).
    pub fn velocity_unit_rpm(&self) -> f64 {
        self.scale_of("goal_velocity")
    }

    /// One velocity step in encoder ticks per second.
    pub fn ticks_per_s_per_velocity_unit(&self) -> f64 {
        self.velocity_unit_rpm() / 60.0 * self.ticks_per_rev()
    }

    /// The scale of a register every table has (checked when it is parsed).
    fn scale_of(&self, name: &str) -> f64 {
        self.register(name)
            .map(|r| r.scale)
            .expect("a validated table has its required registers")
    }

    /// Whether register 126 is Present Current (XM430) rather than Present Load.
    pub fn senses_current(&self) -> bool {
        self.at(126).is_some_and(|r| r.name == "present_current")
    }
}

/// Validates a control table given as text (`path` names it in errors and gives the key).
pub fn parse_control_table(path: &Path, text: &str) -> Result<ControlTable, ControlTableError> {
    let raw: RawTable = toml::from_str(text).map_err(|e| ControlTableError::Parse {
        file: path.to_path_buf(),
        message: e.to_string().trim_end().to_string(),
    })?;
    let c = Checker { file: path };
    let key = path
        .file_stem()
        .map(|s| s.to_string_lossy().to_lowercase())
        .unwrap_or_default();
    c.positive("no_load_speed_rpm", raw.no_load_speed_rpm)?;
    let mut registers = Vec::new();
    for (name, r) in &raw.registers {
        let field = |f: &str| format!("registers.{name}.{f}");
        if name.is_empty()
            || !name
                .chars()
                .all(|ch| ch.is_ascii_lowercase() || ch.is_ascii_digit() || ch == '_')
        {
            return Err(c.invalid(
                &format!("registers.{name}"),
                format!("{name:?}"),
                "register names are lowercase snake_case",
            ));
        }
        if ![1, 2, 4].contains(&r.size) {
            return Err(c.invalid(&field("size"), r.size, "must be 1, 2 or 4 bytes"));
        }
        let access = match r.access.as_str() {
            "r" => Access::Read,
            "rw" => Access::ReadWrite,
            other => {
                return Err(c.invalid(
                    &field("access"),
                    format!("{other:?}"),
                    "must be \"r\" or \"rw\"",
                ));
            }
        };
        let scale = match r.scale {
            Some(s) => c.positive(&field("scale"), s)?,
            None => 1.0,
        };
        let register = Register {
            name: name.clone(),
            address: r.address,
            size: r.size,
            access,
            unit: r.unit.clone().unwrap_or_default(),
            scale,
            signed: r.signed,
            initial: r.initial,
            range: r.range,
        };
        let [lo, hi] = register.representable();
        if let Some([min, max]) = r.range
            && !(lo <= min && min <= max && max <= hi)
        {
            return Err(c.invalid(
                &field("range"),
                format!("[{min}, {max}]"),
                &format!("must be ordered and inside [{lo}, {hi}] for this size and sign"),
            ));
        }
        let [min, max] = r.range.unwrap_or([lo, hi]);
        if !(min..=max).contains(&r.initial) {
            return Err(c.invalid(
                &field("initial"),
                r.initial,
                &format!("must be inside [{min}, {max}]"),
            ));
        }
        registers.push(register);
    }
    registers.sort_by_key(|r| r.address);
    for pair in registers.windows(2) {
        if pair[0].span().end > pair[1].address {
            return Err(c.invalid(
                &format!("registers.{}.address", pair[1].name),
                pair[1].address,
                &format!(
                    "overlaps registers.{} ({}..{})",
                    pair[0].name,
                    pair[0].address,
                    pair[0].span().end
                ),
            ));
        }
    }
    let table = ControlTable {
        key,
        model: raw.model,
        model_number: raw.model_number,
        firmware_version: raw.firmware_version,
        no_load_speed_rpm: raw.no_load_speed_rpm,
        registers,
    };
    for name in REQUIRED {
        if table.register(name).is_none() {
            return Err(c.missing(
                &format!("registers.{name}"),
                "the rig and the emulator need this register",
            ));
        }
    }
    if table.register("present_current").is_none() && table.register("present_load").is_none() {
        return Err(c.missing(
            "registers.present_current",
            "a table needs present_current or present_load (address 126)",
        ));
    }
    if table.register("present_input_voltage").is_none()
        || table.register("present_temperature").is_none()
    {
        return Err(c.missing(
            "registers.present_input_voltage, registers.present_temperature",
            "the status block needs both",
        ));
    }
    let model_register = table.register("model_number").expect("checked above");
    if model_register.initial != i64::from(table.model_number) {
        return Err(c.invalid(
            "registers.model_number.initial",
            model_register.initial,
            &format!("must equal model_number = {}", table.model_number),
        ));
    }
    let torque = table.register("torque_enable").expect("checked above");
    if torque.address != EEPROM_END {
        return Err(c.invalid(
            "registers.torque_enable.address",
            torque.address,
            &format!(
                "Protocol 2.0 servos keep Torque Enable at {EEPROM_END}, the end of the EEPROM"
            ),
        ));
    }
    Ok(table)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped(key: &str) -> ControlTable {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("profiles/servos")
            .join(format!("{key}.toml"));
        parse_control_table(&path, &std::fs::read_to_string(&path).unwrap()).unwrap()
    }

    #[test]
    fn the_shipped_tables_parse_and_match_the_builtins() {
        for (key, model_number) in [("xm430-w350", 1020), ("xl430-w250", 1060), ("mx-28", 30)] {
            let t = shipped(key);
            assert_eq!(t.model_number, model_number, "{key}");
            assert_eq!(ControlTable::builtin(key), Some(&t), "{key}");
            // The e-manual addresses every X-series and MX(2.0) table shares.
            for (name, address, size) in [
                ("model_number", 0, 2),
                ("firmware_version", 6, 1),
                ("id", 7, 1),
                ("baud_rate", 8, 1),
                ("drive_mode", 10, 1),
                ("operating_mode", 11, 1),
                ("homing_offset", 20, 4),
                ("velocity_limit", 44, 4),
                ("max_position_limit", 48, 4),
                ("min_position_limit", 52, 4),
                ("torque_enable", 64, 1),
                ("led", 65, 1),
                ("status_return_level", 68, 1),
                ("hardware_error_status", 70, 1),
                ("goal_velocity", 104, 4),
                ("profile_acceleration", 108, 4),
                ("profile_velocity", 112, 4),
                ("goal_position", 116, 4),
                ("moving", 122, 1),
                ("moving_status", 123, 1),
                ("present_pwm", 124, 2),
                ("present_velocity", 128, 4),
                ("present_position", 132, 4),
                ("present_input_voltage", 144, 2),
                ("present_temperature", 146, 1),
            ] {
                let r = t.register(name).unwrap_or_else(|| panic!("{key}: {name}"));
                assert_eq!((r.address, r.size), (address, size), "{key}: {name}");
            }
            let position = t.register("present_position").unwrap();
            assert_eq!(position.scale * 4096.0, 360.0);
            assert_eq!(t.register("present_velocity").unwrap().scale, 0.229);
            // The units the rig and the emulator use, from the scales, exactly.
            assert_eq!(t.ticks_per_rev(), 4096.0);
            assert_eq!(t.velocity_unit_rpm(), 0.229);
            assert_eq!(t.ticks_per_s_per_velocity_unit(), 0.229 / 60.0 * 4096.0);
            assert_eq!(t.register("present_input_voltage").unwrap().scale, 0.1);
            assert_eq!(t.memory_len(), 147);
        }
        assert_eq!(
            ControlTable::builtin("MX-28(2.0)").map(|t| t.model_number),
            Some(30)
        );
        assert!(ControlTable::builtin("ax-12a").is_none());
    }

    #[test]
    fn register_126_is_current_on_the_xm430_and_load_on_the_others() {
        let xm = ControlTable::builtin("xm430-w350").unwrap();
        let r = xm.at(126).unwrap();
        assert_eq!(
            (r.name.as_str(), r.unit.as_str(), r.scale),
            ("present_current", "mA", 2.69)
        );
        assert!(xm.senses_current());
        for key in ["xl430-w250", "mx-28"] {
            let t = ControlTable::builtin(key).unwrap();
            let r = t.at(126).unwrap();
            assert_eq!(
                (r.name.as_str(), r.unit.as_str(), r.scale),
                ("present_load", "%", 0.1),
                "{key}"
            );
            assert!(r.signed);
            assert!(!t.senses_current());
            assert!(t.register("goal_current").is_none(), "{key}");
        }
    }

    #[test]
    fn values_encode_and_decode_with_their_size_and_sign() {
        let t = ControlTable::builtin("xm430-w350").unwrap();
        let v = t.register("present_velocity").unwrap();
        assert_eq!(v.encode(-2), vec![0xFE, 0xFF, 0xFF, 0xFF]);
        assert_eq!(v.decode(&[0xFE, 0xFF, 0xFF, 0xFF]), -2);
        let voltage = t.register("present_input_voltage").unwrap();
        assert_eq!(voltage.decode(&[0x78, 0x00]), 120);
        assert!((voltage.to_unit(120) - 12.0).abs() < 1e-12);
        assert_eq!(
            t.register("model_number").unwrap().encode(1020),
            vec![0xFC, 0x03]
        );
    }

    #[test]
    fn errors_name_the_file_field_and_value() {
        let text = include_str!("../../profiles/servos/xm430-w350.toml");
        let bad_size = text.replacen("address = 64\nsize = 1", "address = 64\nsize = 3", 1);
        let err = parse_control_table(Path::new("x.toml"), &bad_size)
            .unwrap_err()
            .to_string();
        assert_eq!(
            err,
            "x.toml: registers.torque_enable.size = 3: must be 1, 2 or 4 bytes"
        );
        let overlap = text.replacen("address = 11\n", "address = 10\n", 1);
        let err = parse_control_table(Path::new("x.toml"), &overlap)
            .unwrap_err()
            .to_string();
        assert!(err.contains("x.toml: registers.operating_mode.address = 10: overlaps registers.drive_mode (10..11)"), "{err}");
        let unknown = text.replacen(
            "size = 1\naccess = \"rw\"",
            "size = 1\naccess = \"rw\"\nwidth = 2",
            1,
        );
        let err = parse_control_table(Path::new("x.toml"), &unknown)
            .unwrap_err()
            .to_string();
        assert!(err.contains("x.toml") && err.contains("width"), "{err}");
        let out_of_range = text.replacen("initial = 120", "initial = 70000", 1);
        let err = parse_control_table(Path::new("x.toml"), &out_of_range)
            .unwrap_err()
            .to_string();
        assert!(
            err.contains("registers.present_input_voltage.initial = 70000"),
            "{err}"
        );
    }
}
