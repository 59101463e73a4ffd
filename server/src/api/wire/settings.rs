//! The live settings' bodies (`/api/settings`). A table holds the config's own keys, as the
//! config file spells them (`docs/configuration.md`), so its schema is an open object.

use serde::Serialize;
use utoipa::ToSchema;

/// A config table as JSON: its keys and their values.
pub type Table = serde_json::Map<String, serde_json::Value>;

/// `GET` and `PATCH /api/settings`: the live tables in force.
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct LiveSettings {
    /// `[servo]`: the servo's gains, limits and tracker.
    #[schema(value_type = Object)]
    pub servo: Table,
    /// `[console]`: the page's jog speed.
    #[schema(value_type = Object)]
    pub console: Table,
}

/// `POST /api/settings/save`: where the overlay went, and what it holds (the live keys changed
/// since start).
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct SavedSettings {
    pub path: String,
    #[schema(value_type = Object)]
    pub overlay: Table,
}

impl LiveSettings {
    /// A live key's value, dotted as the config spells it (`servo.gain_at_zero`).
    pub fn key(&self, dotted: &str) -> Option<&serde_json::Value> {
        let (table, key) = dotted.split_once('.')?;
        match table {
            "servo" => self.servo.get(key),
            "console" => self.console.get(key),
            _ => None,
        }
    }
}
