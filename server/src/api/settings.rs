//! Live settings: `GET /api/settings`, `PATCH /api/settings` and `POST /api/settings/save`.
//!
//! What may change while the robot runs is the servo (`[servo]`: its gains, its step and lead
//! limits, its smallest pressure, the tracker for the next target) and the page (`[console]`:
//! the jog speed). A patch is the config's own tables, e.g. `{"servo": {"gain_at_zero": 0.9}}`,
//! merged over the settings in force and checked as a config file is: a bad value or a
//! misspelt key is a 422 that names the key, and changes nothing. The rest of the config (the
//! pressure limits and margins above all, and the control loop's own tuning, which runs in
//! real time) is fixed while the console runs: a patch that touches it is a 422 `not_live`.
//!
//! `POST /api/settings/save` writes the settings changed since start as an overlay config,
//! `settings.toml` in `server.data_dir`, for `softarm serve --config` next time.

use super::wire::{LiveSettings, SavedSettings};
use super::{ApiError, AppState, ErrorBody, ErrorCode};
use crate::events::Level;
use axum::extract::rejection::JsonRejection;
use axum::extract::State;
use axum::Json;
use serde_json::Value;
use std::path::{Path, PathBuf};
use std::sync::{Mutex, MutexGuard, PoisonError};

/// `[console]` in the config.
#[derive(Debug, Clone, PartialEq, serde::Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ConsoleConfig {
    /// The view's speed while a jog key is held (full gamepad deflection), px/s.
    pub jog_px_s: f64,
}

/// The fastest jog, px/s: a frame's worth of it stays inside the tracker's window.
pub const MAX_JOG_PX_S: f64 = 1000.0;

impl ConsoleConfig {
    pub fn validate(&self) -> Result<(), softarm_hardware::config::ConfigError> {
        if !(self.jog_px_s.is_finite() && self.jog_px_s > 0.0 && self.jog_px_s <= MAX_JOG_PX_S) {
            return Err(softarm_hardware::config::ConfigError::new(
                "console.jog_px_s",
                format!("must lie in (0, {MAX_JOG_PX_S}] px/s (got {})", self.jog_px_s),
            ));
        }
        Ok(())
    }
}

/// The tables a patch may change (the fields of [`LiveSettings`]).
pub const LIVE_TABLES: [&str; 2] = ["servo", "console"];
/// Keys of those tables that only matter at start.
pub const START_ONLY: [&str; 1] = ["servo.calibrate_at_start"];

/// The settings in force, and the merged config they started from.
#[derive(Debug)]
pub struct Settings {
    inner: Mutex<Inner>,
    /// Where `save` writes.
    path: PathBuf,
    /// Held by a save while it writes.
    saving: Mutex<()>,
}

#[derive(Debug)]
struct Inner {
    start: toml::Table,
    current: toml::Table,
    servo: crate::servo::ServoConfig,
    console: ConsoleConfig,
}

impl Settings {
    /// From the config the console started with and the TOML it was merged from.
    pub fn new(config: &crate::config::Config, table: toml::Table, data_dir: &Path) -> Self {
        let inner = Inner {
            start: table.clone(),
            current: table,
            servo: config.servo.clone(),
            console: config.console.clone(),
        };
        Self {
            inner: Mutex::new(inner),
            path: data_dir.join("settings.toml"),
            saving: Mutex::new(()),
        }
    }

    fn lock(&self) -> MutexGuard<'_, Inner> {
        self.inner.lock().unwrap_or_else(PoisonError::into_inner)
    }

    pub fn servo(&self) -> crate::servo::ServoConfig {
        self.lock().servo.clone()
    }

    pub fn console(&self) -> ConsoleConfig {
        self.lock().console.clone()
    }

    /// The live tables in force.
    pub fn view(&self) -> LiveSettings {
        let inner = self.lock();
        let table = |name: &str| match inner.current.get(name).map(serde_json::to_value) {
            Some(Ok(Value::Object(keys))) => keys,
            _ => serde_json::Map::new(),
        };
        LiveSettings {
            servo: table("servo"),
            console: table("console"),
        }
    }

    /// Applies a patch: every key it sets must be live, and the whole config must still load.
    /// Answers the keys it set, dotted.
    pub fn patch(&self, patch: &Value) -> Result<Vec<String>, ApiError> {
        let invalid = |code: ErrorCode, message: String| ApiError::new(code, message);
        let Some(object) = patch.as_object() else {
            return Err(invalid(
                ErrorCode::InvalidSettings,
                "a patch is an object of the config's tables, like {\"servo\": {\"gain_at_zero\": 0.9}}".into(),
            ));
        };
        let mut keys = Vec::new();
        for (table, value) in object {
            if !LIVE_TABLES.contains(&table.as_str()) {
                return Err(if KNOWN_TABLES.contains(&table.as_str()) {
                    invalid(ErrorCode::NotLive, format!("{table}: not editable while the console runs (only {} are); set it in a --config file and restart", LIVE_TABLES.join(" and ")))
                } else {
                    invalid(ErrorCode::UnknownKey, format!("{table}: no such table in the config"))
                });
            }
            let Some(entries) = value.as_object() else {
                return Err(invalid(
                    ErrorCode::InvalidSettings,
                    format!("{table}: must be a table of settings"),
                ));
            };
            for (key, v) in entries {
                let dotted = format!("{table}.{key}");
                if START_ONLY.contains(&dotted.as_str()) {
                    return Err(invalid(
                        ErrorCode::NotLive,
                        format!("{dotted}: only matters at start; set it in a --config file"),
                    ));
                }
                if v.is_null() || v.is_object() {
                    return Err(invalid(
                        ErrorCode::InvalidSetting,
                        format!("{dotted}: must be a value (got {v})"),
                    ));
                }
                keys.push(dotted);
            }
        }
        let top: toml::Table = toml::Value::try_from(patch)
            .ok()
            .and_then(|v| v.as_table().cloned())
            .ok_or_else(|| {
                invalid(
                    ErrorCode::InvalidSettings,
                    "the patch has a value TOML cannot hold".into(),
                )
            })?;
        let mut inner = self.lock();
        let candidate = crate::config::merged(&inner.current, top);
        let config = crate::config::from_table("settings", candidate.clone()).map_err(|e| match e {
            crate::config::ConfigLoadError::Invalid { key, reason, .. } => {
                invalid(ErrorCode::InvalidSetting, format!("{key}: {reason}"))
            }
            other => invalid(ErrorCode::InvalidSetting, other.to_string()),
        })?;
        inner.current = candidate;
        inner.servo = config.servo;
        inner.console = config.console;
        Ok(keys)
    }

    /// The live keys whose value differs from the start, as an overlay config.
    pub fn overlay(&self) -> toml::Table {
        let inner = self.lock();
        let mut out = toml::Table::new();
        for table in LIVE_TABLES {
            let (Some(now), start) = (
                inner.current.get(table).and_then(toml::Value::as_table),
                inner.start.get(table).and_then(toml::Value::as_table),
            ) else {
                continue;
            };
            let changed: toml::Table = now
                .iter()
                .filter(|(k, v)| start.and_then(|s| s.get(*k)) != Some(*v))
                .map(|(k, v)| (k.clone(), v.clone()))
                .collect();
            if !changed.is_empty() {
                out.insert(table.into(), toml::Value::Table(changed));
            }
        }
        out
    }

    /// Writes [`Self::overlay`] to `settings.toml` ([`crate::durable::replace`]); answers the
    /// path.
    pub fn save(&self) -> std::io::Result<(PathBuf, toml::Table)> {
        // One save at a time: two would share the temporary file.
        let _one = self.saving.lock().unwrap_or_else(PoisonError::into_inner);
        let overlay = self.overlay();
        let text = format!(
            "# softarm live settings, saved from the console: use with `softarm serve --config {}`\n{}",
            self.path.display(),
            toml::to_string(&overlay).map_err(std::io::Error::other)?
        );
        crate::durable::replace(&self.path, text.as_bytes())?;
        Ok((self.path.clone(), overlay))
    }
}

/// The config's tables: any other is an unknown key.
const KNOWN_TABLES: [&str; 7] = ["server", "control", "servo", "console", "robot", "sim", "rig"];

#[utoipa::path(get, path = "/api/settings", tag = "settings", security(("bearer" = [])), responses((status = 200, description = "the live settings: the config's own tables and keys", body = LiveSettings), (status = 401, description = "no or a wrong token", body = ErrorBody)))]
pub async fn get_settings(State(app): State<AppState>) -> Json<LiveSettings> {
    Json(app.settings.view())
}

#[utoipa::path(patch, path = "/api/settings", tag = "settings", security(("bearer" = [])), request_body(content = Value, description = "the config's own tables, e.g. {\"servo\": {\"gain_at_zero\": 0.9}}. Only [servo] (but calibrate_at_start) and [console] are live; pressure limits, margins and the control loop are not (422 not_live)"), responses((status = 200, description = "the settings now in force, as GET answers", body = LiveSettings), (status = 401, description = "no or a wrong token", body = ErrorBody), (status = 422, description = "a bad value or an unknown key (invalid_setting, unknown_key, naming it), or a key that is not live (not_live)", body = ErrorBody)))]
pub async fn patch_settings(
    State(app): State<AppState>,
    body: Result<Json<Value>, JsonRejection>,
) -> Result<Json<LiveSettings>, ApiError> {
    let Json(patch) = body?;
    let keys = app.settings.patch(&patch)?;
    app.servo.set_config(app.settings.servo());
    let view = app.settings.view();
    if !keys.is_empty() {
        let said: Vec<String> = keys
            .iter()
            .map(|k| format!("{k} = {}", view.key(k).unwrap_or(&Value::Null)))
            .collect();
        app.event(Level::Info, format!("settings: {}", said.join(", ")));
    }
    Ok(Json(view))
}

#[utoipa::path(post, path = "/api/settings/save", tag = "settings", security(("bearer" = [])), responses((status = 200, description = "the settings changed since start, written as an overlay config for `softarm serve --config PATH`", body = SavedSettings), (status = 401, description = "no or a wrong token", body = ErrorBody), (status = 503, description = "the file could not be written", body = ErrorBody)))]
pub async fn save_settings(State(app): State<AppState>) -> Result<Json<SavedSettings>, ApiError> {
    let settings = app.settings.clone();
    let (path, overlay) = tokio::task::spawn_blocking(move || settings.save())
        .await
        .map_err(ApiError::internal)?
        .map_err(|e| ApiError::new(ErrorCode::SaveFailed, format!("cannot write the settings: {e}")))?;
    app.event(Level::Info, format!("settings saved to {}", path.display()));
    let overlay = match serde_json::to_value(&overlay) {
        Ok(Value::Object(keys)) => keys,
        _ => serde_json::Map::new(),
    };
    Ok(Json(SavedSettings {
        path: path.display().to_string(),
        overlay,
    }))
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn settings() -> Settings {
        let (config, table) = crate::config::load_with_table(&[]).unwrap();
        Settings::new(
            &config,
            table,
            &std::env::temp_dir().join(format!("softarm-settings-{}", std::process::id())),
        )
    }

    #[test]
    fn a_patch_applies_live_keys_and_refuses_the_rest_by_name() {
        let s = settings();
        assert_eq!(
            s.patch(&json!({"servo": {"gain_at_zero": 0.9}, "console": {"jog_px_s": 50}}))
                .unwrap(),
            vec!["console.jog_px_s", "servo.gain_at_zero"]
        );
        assert_eq!(s.servo().gain_at_zero, 0.9);
        assert_eq!(s.console().jog_px_s, 50.0);
        assert_eq!(s.view().servo["gain_at_zero"], json!(0.9));
        for (patch, named) in [
            (json!({"servo": {"gain_at_zer": 1.0}}), "servo.gain_at_zer"),
            (json!({"servo": {"max_step_pa": -1.0}}), "servo.max_step_pa"),
            (json!({"servo": {"tracker": "magic"}}), "servo.tracker"),
            (json!({"robot": {"spam": {"max_pressure_pa": 1.0}}}), "robot"),
            (json!({"control": {"pressure_margin_pa": 1.0}}), "control"),
            (
                json!({"servo": {"calibrate_at_start": false}}),
                "servo.calibrate_at_start",
            ),
            (json!({"nonsense": {}}), "nonsense"),
            (json!({"console": {"jog_px_s": null}}), "console.jog_px_s"),
        ] {
            let e = s.patch(&patch).unwrap_err();
            assert_eq!(e.status(), axum::http::StatusCode::UNPROCESSABLE_ENTITY, "{patch}");
            assert!(e.message.contains(named), "{patch}: {}", e.message);
        }
        // Nothing the refused patches held was applied.
        assert_eq!(s.servo().gain_at_zero, 0.9);
        assert!(s.servo().max_step_pa > 0.0);
        let overlay = s.overlay();
        assert_eq!(overlay["servo"]["gain_at_zero"].as_float(), Some(0.9));
        assert_eq!(
            overlay["console"]["jog_px_s"]
                .as_integer()
                .map(|v| v as f64)
                .or(overlay["console"]["jog_px_s"].as_float()),
            Some(50.0)
        );
        assert_eq!(overlay["servo"].as_table().map(toml::Table::len), Some(1), "{overlay}");
    }

    /// Every live number, patched to any f64 a client can send (JSON carries no NaN or
    /// infinity; a config file can, and `positive` refuses them): refused by name, or applied
    /// within the bounds a robot can live with. Nothing past them reaches a wait or a step.
    #[test]
    fn every_live_number_is_refused_by_name_or_applied_within_its_bounds() {
        let s = settings();
        let numbers: Vec<(String, String)> = ["servo", "console"]
            .iter()
            .flat_map(|table| {
                let view = serde_json::to_value(s.view()).unwrap();
                view[*table]
                    .as_object()
                    .into_iter()
                    .flatten()
                    .filter(|(_, v)| v.is_number())
                    .map(|(k, _)| (table.to_string(), k.clone()))
                    .collect::<Vec<_>>()
            })
            .collect();
        assert!(numbers.len() >= 15, "{numbers:?}");
        for (table, key) in numbers {
            for v in [1e308, -1e308, 1e19, -1.0, 0.0, -0.0, 5e-324, 1e-300, f64::MAX] {
                // Each on a fresh console's settings: one value, not what earlier ones left.
                let s = settings();
                let patch = json!({ table.as_str(): { key.as_str(): v } });
                match s.patch(&patch) {
                    Err(e) => assert!(e.message.contains(&format!("{table}.{key}")), "{patch}: {}", e.message),
                    Ok(_) => {
                        let servo = s.servo();
                        assert!(servo.calibration_settle_s <= crate::servo::config::MAX_CALIBRATION_SETTLE_S);
                        assert!(servo.max_step_pa <= 100_000.0 && servo.lead_pa <= 100_000.0, "{patch}");
                        assert!(servo.gain_at_zero <= 10.0 && servo.gain_at_infinity <= 10.0, "{patch}");
                        assert!(s.console().jog_px_s.is_finite(), "{patch}");
                    }
                }
            }
        }
    }

    #[test]
    fn saved_settings_load_as_a_config_overlay() {
        let s = settings();
        s.patch(&json!({"servo": {"lead_pa": 2500.0, "tracker": "kcf"}}))
            .unwrap();
        let (path, _) = s.save().unwrap();
        let config = crate::config::load(&[path]).unwrap();
        assert_eq!(config.servo.lead_pa, 2500.0);
        assert_eq!(config.servo.tracker, crate::vision::tracker::TrackerKind::Kcf);
    }
}
