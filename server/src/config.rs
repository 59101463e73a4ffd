//! Loading the console's TOML config: the built-in `config/default.toml`, then each `--config`
//! file layered over it (later files override earlier ones, table by table).
//!
//! Unknown keys, wrong types and out-of-range values are refused with the key named.

use crate::rig_config::RigConfig;
use serde::Deserialize;
use softarm_hardware::config::RobotConfig;
use softarm_hardware::sim::config::SimConfig;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};

/// The compiled-in default, so the binary works from any directory.
pub const DEFAULT_TOML: &str = include_str!("../../config/default.toml");

/// The whole config file.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    pub server: ServerConfig,
    pub control: crate::control::ControlConfig,
    pub servo: crate::servo::ServoConfig,
    /// `[console]`: the page's own settings (the jog speed).
    pub console: crate::api::settings::ConsoleConfig,
    pub robot: RobotConfig,
    /// The simulated robot; only the sim backend uses it.
    pub sim: SimConfig,
    /// The real robot's I/O; only the Modbus backend uses it.
    #[serde(default)]
    pub rig: Option<RigConfig>,
}

/// `[server]`: where the console listens and what it serves.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ServerConfig {
    pub bind: String,
    /// Where the console keeps what outlives a run (the named poses): by default
    /// `$XDG_DATA_HOME/softarm`, else `~/.local/share/softarm`.
    #[serde(default)]
    pub data_dir: Option<PathBuf>,
    #[serde(default)]
    pub token: Option<String>,
    /// Serve the page from this directory instead of the copy embedded in the binary (for
    /// working on the page without rebuilding).
    #[serde(default)]
    pub web_dir: Option<PathBuf>,
    /// Inflate the backbone to its nominal pressure when the console starts.
    pub inflate_backbone_at_start: bool,
    /// The viewer token (else SOFTARM_VIEWER_TOKEN): it reads and watches, never commands.
    #[serde(default)]
    pub viewer_token: Option<String>,
    /// The control lease lapses after this long without a command or renewal from its holder, s.
    pub lease_timeout_s: f64,
    /// Browser origins allowed on `/ws` besides the console's own, like "https://lab.example".
    #[serde(default)]
    pub allowed_origins: Vec<String>,
    /// The largest request body, bytes: 413 beyond.
    pub max_body_bytes: usize,
    /// The largest websocket message from a client, bytes: the connection closes with 1009.
    pub max_ws_message_bytes: usize,
    /// Websocket viewers at once: 503 beyond.
    pub max_viewers: usize,
    /// A connection must send a request's headers within this long, s.
    pub header_read_timeout_s: f64,
    /// A request's body must arrive within this long once its token is checked, s: 408 beyond.
    pub body_read_timeout_s: f64,
    /// Open connections that have not yet presented a valid token: past it, the oldest of them
    /// is shed (never an authenticated one, so a flood cannot shut out the e-stop).
    pub max_connections: usize,
    /// The recordings directory keeps at most this much; the oldest files go first, GB.
    pub recordings_keep_gb: f64,
    /// Below this much free disk space the recording stops (the robot runs on), MB.
    pub recordings_min_free_mb: f64,
    /// How the camera is recorded: "h264" (a video stream and a still a second) or "jpeg"
    /// (every frame a JPEG, about twenty times the size).
    pub recording_video: crate::record::video::VideoCodec,
    /// The recorded H.264 stream's rate, kbit/s.
    pub recording_video_kbps: u32,
}

impl ServerConfig {
    /// Checks the limits: each names its key.
    pub fn validate(&self) -> Result<(), softarm_hardware::config::ConfigError> {
        use softarm_hardware::config::ConfigError;
        let positive = |key: &str, v: f64, max: f64| {
            if v.is_finite() && v > 0.0 && v <= max {
                Ok(())
            } else {
                Err(ConfigError::new(
                    format!("server.{key}"),
                    format!("must lie in (0, {max}] (got {v})"),
                ))
            }
        };
        positive("lease_timeout_s", self.lease_timeout_s, 3600.0)?;
        positive("header_read_timeout_s", self.header_read_timeout_s, 600.0)?;
        positive("body_read_timeout_s", self.body_read_timeout_s, 600.0)?;
        positive("recordings_keep_gb", self.recordings_keep_gb, 1e6)?;
        if !(self.recordings_min_free_mb.is_finite() && self.recordings_min_free_mb >= 0.0) {
            return Err(ConfigError::new(
                "server.recordings_min_free_mb",
                format!("must be a size in MB, 0 or more (got {})", self.recordings_min_free_mb),
            ));
        }
        if !(50..=50_000).contains(&self.recording_video_kbps) {
            return Err(ConfigError::new(
                "server.recording_video_kbps",
                format!("must lie in 50..=50000 kbit/s (got {})", self.recording_video_kbps),
            ));
        }
        for (key, v, min) in [
            ("max_body_bytes", self.max_body_bytes, 1024),
            ("max_ws_message_bytes", self.max_ws_message_bytes, 1024),
            ("max_viewers", self.max_viewers, 1),
            ("max_connections", self.max_connections, 16),
        ] {
            if v < min || v > 1 << 30 {
                return Err(ConfigError::new(
                    format!("server.{key}"),
                    format!("must lie in {min}..={} (got {v})", 1 << 30),
                ));
            }
        }
        for (i, o) in self.allowed_origins.iter().enumerate() {
            let ok = o.split_once("://").is_some_and(|(scheme, host)| {
                matches!(scheme, "http" | "https")
                    && !host.trim_end_matches('/').is_empty()
                    && !host.trim_end_matches('/').contains('/')
            });
            if !ok {
                return Err(ConfigError::new(
                    format!("server.allowed_origins[{i}]"),
                    format!("must be an origin like \"https://lab.example:8080\" (got {o:?})"),
                ));
            }
        }
        if self.viewer_token.as_deref().is_some_and(|v| v.trim().is_empty()) {
            return Err(ConfigError::new(
                "server.viewer_token",
                "must not be empty (leave it out for no viewer token)",
            ));
        }
        Ok(())
    }

    pub fn bind_addr(&self) -> Result<SocketAddr, ConfigLoadError> {
        self.bind.parse().map_err(|_| ConfigLoadError::Invalid {
            source_name: "config".into(),
            key: "server.bind".into(),
            reason: format!("must be ADDRESS:PORT, like 127.0.0.1:8080 (got {:?})", self.bind),
        })
    }
}

/// A config that cannot be used. Every message is one line and names the file and key.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ConfigLoadError {
    #[error("cannot read config {path}: {reason}")]
    Read { path: String, reason: String },
    #[error("{path}:{line}: {reason}")]
    Syntax { path: String, line: usize, reason: String },
    #[error("{source_name}: {key}: {reason}")]
    Invalid {
        source_name: String,
        key: String,
        reason: String,
    },
}

/// Parses one TOML document, with a one-line error giving its line number.
fn parse(text: &str, name: &str) -> Result<toml::Table, ConfigLoadError> {
    text.parse::<toml::Table>().map_err(|e| {
        let line = e
            .span()
            .map_or(0, |s| text[..s.start.min(text.len())].lines().count().max(1));
        ConfigLoadError::Syntax {
            path: name.into(),
            line,
            reason: e.message().replace('\n', " "),
        }
    })
}

/// Recursively overrides `base` with `top`: tables merge, any other value replaces. A Modbus
/// channel entry (a table with a `table` key, as `{ table = "coil", address = 1 }`) replaces
/// the entry below it whole: its keys belong together, and a coil over a register must not
/// keep the register's `type`.
fn merge(base: &mut toml::Table, top: toml::Table) {
    for (key, value) in top {
        match (base.get_mut(&key), value) {
            (Some(toml::Value::Table(b)), toml::Value::Table(t)) if !t.contains_key("table") => merge(b, t),
            (_, v) => {
                base.insert(key, v);
            }
        }
    }
}

/// Whether `table` defines the dotted `key` (array indices and all).
fn defines(table: &toml::Table, key: &str) -> bool {
    let mut current = Some(table);
    let parts: Vec<&str> = key.split('.').collect();
    for (i, part) in parts.iter().enumerate() {
        let (name, index) = match part.split_once('[') {
            Some((n, rest)) => (n, rest.trim_end_matches(']').parse::<usize>().ok()),
            None => (*part, None),
        };
        let value = current.and_then(|t| t.get(name));
        let value = match (value, index) {
            (Some(toml::Value::Array(a)), Some(k)) => a.get(k),
            (v, _) => v,
        };
        match value {
            Some(toml::Value::Table(t)) => current = Some(t),
            Some(_) => return i + 1 == parts.len(),
            None => return false,
        }
    }
    true
}

/// The documented real-rig profile, compiled in (the sim rig's register map by default).
pub const HARDWARE_TOML: &str = include_str!("../../config/hardware.toml");

/// `server.data_dir`, or the user's data directory.
pub fn data_dir(server: &ServerConfig) -> PathBuf {
    if let Some(dir) = &server.data_dir {
        return dir.clone();
    }
    let base = std::env::var_os("XDG_DATA_HOME")
        .filter(|v| !v.is_empty())
        .map(PathBuf::from)
        .or_else(|| std::env::var_os("HOME").map(|h| PathBuf::from(h).join(".local/share")));
    base.unwrap_or_else(|| PathBuf::from(".")).join("softarm")
}

/// The built-in default with the built-in `config/hardware.toml` over it.
pub fn hardware_profile() -> Result<Config, ConfigLoadError> {
    load_layers(vec![
        (
            "built-in config/default.toml".into(),
            parse(DEFAULT_TOML, "config/default.toml")?,
        ),
        (
            "built-in config/hardware.toml".into(),
            parse(HARDWARE_TOML, "config/hardware.toml")?,
        ),
    ])
}

/// Loads the built-in default, layered with `files` in order.
pub fn load(files: &[PathBuf]) -> Result<Config, ConfigLoadError> {
    load_with_table(files).map(|(config, _)| config)
}

/// [`load`], and the merged TOML it came from (the base the live settings patch).
pub fn load_with_table(files: &[PathBuf]) -> Result<(Config, toml::Table), ConfigLoadError> {
    let mut layers = vec![(
        "built-in config/default.toml".to_string(),
        parse(DEFAULT_TOML, "config/default.toml")?,
    )];
    for path in files {
        let name = path.display().to_string();
        let text = std::fs::read_to_string(path).map_err(|e| ConfigLoadError::Read {
            path: name.clone(),
            reason: e.to_string(),
        })?;
        layers.push((name.clone(), parse(&text, &name)?));
    }
    let mut merged = toml::Table::new();
    for (_, layer) in &layers {
        merge(&mut merged, layer.clone());
    }
    Ok((load_layers(layers)?, merged))
}

/// A whole merged config, checked as a file would be (the live settings' candidate); errors
/// are blamed on `name`.
pub fn from_table(name: &str, table: toml::Table) -> Result<Config, ConfigLoadError> {
    load_layers(vec![(name.to_string(), table)])
}

/// `top` merged over `base`, tables key by key.
pub fn merged(base: &toml::Table, top: toml::Table) -> toml::Table {
    let mut out = base.clone();
    merge(&mut out, top);
    out
}

/// Merges named TOML layers (later win) and checks the result.
fn load_layers(layers: Vec<(String, toml::Table)>) -> Result<Config, ConfigLoadError> {
    let mut merged = toml::Table::new();
    for (_, layer) in &layers {
        merge(&mut merged, layer.clone());
    }
    // The file to blame for a key is the last one that sets it; for a check across keys (one
    // must not exceed another), the last one that sets any of them.
    let blame_any = |keys: &[&str]| -> String {
        layers
            .iter()
            .rev()
            .find(|(_, t)| keys.iter().any(|k| defines(t, k)))
            .map_or_else(|| "config".to_string(), |(n, _)| n.clone())
    };
    let blame = |key: &str| blame_any(&[key]);
    // A check across keys names the others it involves (`ConfigError::also`).
    let blame_check = |e: &softarm_hardware::config::ConfigError| -> String {
        let keys: Vec<&str> = std::iter::once(e.key.as_str())
            .chain(e.also.iter().map(String::as_str))
            .collect();
        blame_any(&keys)
    };
    let config: Config = serde_path_to_error::deserialize(toml::Value::Table(merged)).map_err(|e| {
        let key = e.path().to_string();
        let reason = e.inner().to_string().replace('\n', " ").trim().to_string();
        // The path of an unknown field may or may not end with the field's own name.
        let unknown = reason
            .strip_prefix("unknown field `")
            .and_then(|r| r.split('`').next())
            .map(str::to_string);
        let full = match &unknown {
            Some(field) if key == "." || key.is_empty() => field.clone(),
            Some(field) if !key.ends_with(field.as_str()) => format!("{key}.{field}"),
            _ => key.clone(),
        };
        ConfigLoadError::Invalid {
            source_name: blame(&full),
            key: full,
            reason,
        }
    })?;
    config
        .robot
        .validate()
        .and_then(|()| config.sim.validate())
        .and_then(|()| config.control.validate())
        .and_then(|()| config.servo.validate())
        .and_then(|()| config.console.validate())
        .and_then(|()| config.rig.as_ref().map_or(Ok(()), RigConfig::validate))
        .and_then(|()| config.server.validate())
        .map_err(|e| ConfigLoadError::Invalid {
            source_name: blame_check(&e),
            key: e.key.clone(),
            reason: e.reason,
        })?;
    config.server.bind_addr().map_err(|e| match e {
        ConfigLoadError::Invalid { key, reason, .. } => ConfigLoadError::Invalid {
            source_name: blame(&key),
            key,
            reason,
        },
        other => other,
    })?;
    Ok(config)
}

/// Every `.toml` file in a directory, sorted (used by the test that loads all of `config/`).
pub fn toml_files_in(dir: &Path) -> std::io::Result<Vec<PathBuf>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    files.sort();
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &Path, name: &str, text: &str) -> PathBuf {
        let path = dir.join(name);
        std::fs::write(&path, text).unwrap();
        path
    }

    fn scratch(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("softarm-config-{name}-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn every_file_in_config_loads() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../config");
        let files = toml_files_in(&dir).unwrap();
        assert!(files.len() >= 3, "{files:?}");
        for file in files {
            load(std::slice::from_ref(&file)).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
        }
    }

    #[test]
    fn default_is_the_papers_robot() {
        let c = load(&[]).unwrap();
        assert_eq!(c.robot.length_m, 0.42);
        assert_eq!(c.robot.backbone.diameter_m, 0.048);
        assert_eq!(c.robot.spam.flat_width_m, 0.038);
        assert_eq!(c.robot.spam.wall_thickness_m, 0.000051);
        assert_eq!(c.robot.spam.oring_outer_diameter_m, 0.00446);
        assert_eq!(c.robot.spam.oring_spacing_m, 0.035);
        let a = c.robot.spam.angles_rad;
        assert!(((a[1] - a[0]).to_degrees() - 120.0).abs() < 1e-9 && ((a[2] - a[1]).to_degrees() - 120.0).abs() < 1e-9);
    }

    #[test]
    fn later_files_override_and_bad_files_name_the_key() {
        let dir = scratch("layers");
        let a = write(&dir, "a.toml", "[robot.spam]\nmax_pressure_pa = 1000.0\n");
        let b = write(&dir, "b.toml", "[robot.spam]\nmax_pressure_pa = 2000.0\n");
        assert_eq!(
            load(&[a.clone(), b.clone()]).unwrap().robot.spam.max_pressure_pa,
            2000.0
        );
        assert_eq!(load(&[b, a.clone()]).unwrap().robot.spam.max_pressure_pa, 1000.0);

        let unknown = write(&dir, "unknown.toml", "[robot.spam]\nmax_presure_pa = 1.0\n");
        let e = load(&[a.clone(), unknown]).unwrap_err().to_string();
        assert!(
            e.contains("unknown.toml") && e.contains("robot.spam.max_presure_pa"),
            "{e}"
        );

        let range = write(&dir, "range.toml", "[robot.backbone]\nmax_pressure_pa = -5.0\n");
        let e = load(&[range]).unwrap_err().to_string();
        assert!(
            e.contains("range.toml") && e.contains("robot.backbone.max_pressure_pa"),
            "{e}"
        );

        let wrong_type = write(&dir, "type.toml", "[robot]\nlength_m = \"long\"\n");
        let e = load(&[wrong_type]).unwrap_err().to_string();
        assert!(e.contains("robot.length_m"), "{e}");

        let syntax = write(&dir, "syntax.toml", "[robot\nlength_m = 1\n");
        let e = load(&[syntax]).unwrap_err().to_string();
        assert!(e.contains("syntax.toml:1") && !e.contains('\n'), "{e}");

        let bind = write(&dir, "bind.toml", "[server]\nbind = \"nowhere\"\n");
        let e = load(&[bind]).unwrap_err().to_string();
        assert!(e.contains("bind.toml") && e.contains("server.bind"), "{e}");

        let missing = load(&[dir.join("absent.toml")]).unwrap_err().to_string();
        assert!(missing.contains("absent.toml"), "{missing}");
    }

    /// A check across keys blames the layer that set the other key: here the limit, set below
    /// the default's nominal pressure (the key the error names).
    #[test]
    fn a_check_across_keys_blames_the_layer_that_set_either() {
        let config = load_layers(vec![
            ("default".into(), parse(DEFAULT_TOML, "config/default.toml").unwrap()),
            (
                "limit.toml".into(),
                "[robot.backbone]\nmax_pressure_pa = 1.0\n".parse().unwrap(),
            ),
        ]);
        let e = config.unwrap_err().to_string();
        assert!(
            e.starts_with("limit.toml") && e.contains("robot.backbone.nominal_pressure_pa"),
            "{e}"
        );
    }

    #[test]
    fn a_law_that_does_not_exist_names_servo_law() {
        let config = load_layers(vec![
            ("default".into(), parse(DEFAULT_TOML, "config/default.toml").unwrap()),
            ("law.toml".into(), "[servo]\nlaw = \"mpc\"\n".parse().unwrap()),
        ]);
        let e = config.unwrap_err().to_string();
        assert!(e.contains("law.toml") && e.contains("servo.law"), "{e}");
    }

    #[test]
    fn a_channel_entry_in_an_overlay_replaces_the_one_below_whole() {
        let overlay: toml::Table = "[rig.supply]\nvalve = { table = \"coil\", address = 1 }\n"
            .parse()
            .unwrap();
        let config = load_layers(vec![
            ("default".into(), parse(DEFAULT_TOML, "config/default.toml").unwrap()),
            ("hardware".into(), parse(HARDWARE_TOML, "config/hardware.toml").unwrap()),
            ("coil.toml".into(), overlay),
        ])
        .unwrap();
        let rig = config.rig.as_ref().unwrap();
        let valve = format!("{:?}", rig.supply.as_ref().unwrap());
        assert!(valve.contains("Coil") && valve.contains("address: 1"), "{valve}");
        // Any other key still merges: the valves below are all still there.
        let merged = merged(
            &parse(HARDWARE_TOML, "config/hardware.toml").unwrap(),
            "[rig.valves.spam1_inlet]\nmax_v = 5.0\n".parse().unwrap(),
        );
        let inlet = &merged["rig"]["valves"]["spam1_inlet"];
        assert_eq!(inlet["max_v"].as_float(), Some(5.0));
        assert_eq!(inlet["address"].as_integer(), Some(30000));
    }

    /// Every leaf key of a table, dotted.
    fn leaves(table: &toml::Table, prefix: &str, out: &mut Vec<String>) {
        for (k, v) in table {
            let key = if prefix.is_empty() {
                k.clone()
            } else {
                format!("{prefix}.{k}")
            };
            match v {
                toml::Value::Table(t) => leaves(t, &key, out),
                _ => out.push(key),
            }
        }
    }

    /// An overlay setting dotted `key` to `value`.
    fn overlay(key: &str, value: toml::Value) -> toml::Table {
        let mut parts: Vec<&str> = key.split('.').collect();
        let last = parts.pop().unwrap_or_default();
        let mut table = toml::Table::new();
        table.insert(last.to_string(), value);
        for part in parts.into_iter().rev() {
            let mut outer = toml::Table::new();
            outer.insert(part.to_string(), toml::Value::Table(table));
            table = outer;
        }
        table
    }

    fn hostile_value() -> impl proptest::strategy::Strategy<Value = toml::Value> {
        use proptest::prelude::*;
        prop_oneof![
            any::<i64>().prop_map(toml::Value::Integer),
            any::<f64>().prop_map(toml::Value::Float),
            prop_oneof![
                Just(f64::NAN),
                Just(f64::INFINITY),
                Just(-f64::INFINITY),
                Just(0.0),
                Just(-1.0),
                Just(1e300),
                Just(-1e-300)
            ]
            .prop_map(toml::Value::Float),
            any::<bool>().prop_map(toml::Value::Boolean),
            ".{0,20}".prop_map(toml::Value::String),
            proptest::collection::vec(any::<f64>().prop_map(toml::Value::Float), 0..5).prop_map(toml::Value::Array),
            Just(toml::Value::Table(toml::Table::new())),
        ]
    }

    proptest::proptest! {
        #![proptest_config(proptest::test_runner::Config { cases: 512, ..Default::default() })]

        /// Fuzzing the loader: any key of the config, given any value, either loads or is
        /// refused with an error that names that key (or its table) and the file. It never panics.
        #[test]
        fn any_value_for_any_key_loads_or_names_the_key(pick in proptest::prelude::any::<proptest::sample::Index>(), value in hostile_value(), profile in proptest::prelude::any::<bool>()) {
            let mut base = vec![("built-in config/default.toml".to_string(), parse(DEFAULT_TOML, "config/default.toml").unwrap())];
            if profile {
                base.push(("built-in config/hardware.toml".to_string(), parse(HARDWARE_TOML, "config/hardware.toml").unwrap()));
            }
            let mut keys = Vec::new();
            for (_, t) in &base {
                leaves(t, "", &mut keys);
            }
            let key = pick.get(&keys).clone();
            let mut layers = base;
            layers.push(("fuzz.toml".to_string(), overlay(&key, value.clone())));
            match load_layers(layers) {
                Ok(_) => {}
                Err(ConfigLoadError::Invalid { source_name, key: named, reason }) => {
                    let table = key.rsplit_once('.').map_or("", |(t, _)| t);
                    let related = named.starts_with(&key) || key.starts_with(named.trim_end_matches('.')) || named.starts_with(table);
                    proptest::prop_assert!(related, "{key} = {value:?}: the error names {named}: {reason}");
                    proptest::prop_assert_eq!(source_name, "fuzz.toml", "{} = {:?}: blamed on another file ({})", key, value, reason);
                    proptest::prop_assert!(!reason.contains('\n'));
                }
                Err(other) => proptest::prop_assert!(false, "{key} = {value:?}: {other}"),
            }
        }

        /// Any text as a config file: it parses, or fails with a one-line error that names the
        /// file and a line.
        #[test]
        fn any_text_parses_or_fails_on_one_line(text in r#"(\PC|\n|=|\[|\]|"|\.){0,200}"#) {
            match parse(&text, "fuzz.toml") {
                Ok(table) => {
                    let _ = load_layers(vec![("built-in".into(), parse(DEFAULT_TOML, "config/default.toml").unwrap()), ("fuzz.toml".into(), table)]);
                }
                Err(e) => {
                    let line = e.to_string();
                    proptest::prop_assert!(line.starts_with("fuzz.toml:") && !line.contains('\n'), "{line}");
                }
            }
        }
    }
}
