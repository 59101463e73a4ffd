//! Named poses: the setpoints saved under a name ("look_at_table"), listed, read, removed and
//! gone back to. They live in `poses.json` under `server.data_dir` (default
//! `~/.local/share/softarm`), rewritten whole on every change (a temporary file renamed over
//! the old one), so that they survive a restart and a crash mid-write. Saving and removing need
//! the operator token; going to one is a command, so it takes the lease.

use super::wire::{NamedPose, PoseRemoved};
use super::{ApiError, AppState, ErrorBody, ErrorCode};
use crate::events::Level;
use axum::extract::rejection::JsonRejection;
use axum::extract::{Path, State};
use axum::Json;
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Mutex;

/// The most poses a console keeps.
pub const MAX_POSES: usize = 256;

/// One saved pose: the four setpoints.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Pose {
    pub backbone_pa: f64,
    pub spam_pa: [f64; 3],
}

/// The poses and the file they live in.
#[derive(Debug)]
pub struct Poses {
    file: PathBuf,
    poses: Mutex<BTreeMap<String, Pose>>,
    /// Why nothing is saved: an unreadable file that could not be moved aside stays as it was.
    kept: Option<String>,
}

/// The poses' file in `server.data_dir`, and the start of the name an unreadable one is moved
/// aside under (the unix time follows).
const FILE: &str = "poses.json";
const UNREADABLE: &str = "poses.json.unreadable-";

/// A `poses.json` that does not parse.
#[derive(Debug, thiserror::Error)]
#[error("{} does not parse ({source}): the console's next start moves it aside and begins with no poses", file.display())]
pub struct PosesUnreadable {
    pub file: std::path::PathBuf,
    pub source: serde_json::Error,
}

/// What `doctor` says of the poses in `dir`: how many are saved, and any file an earlier start
/// moved aside as unreadable (its poses are lost to the console until someone repairs it). A
/// `poses.json` that does not parse fails: the next start will move it aside.
pub fn doctor_check(dir: &std::path::Path) -> Result<String, PosesUnreadable> {
    let file = dir.join(FILE);
    let saved = match std::fs::read_to_string(&file) {
        Ok(text) => match serde_json::from_str::<BTreeMap<String, Pose>>(&text) {
            Ok(p) => format!("{} saved in {}", p.len(), file.display()),
            Err(source) => return Err(PosesUnreadable { file, source }),
        },
        Err(_) => format!("none saved yet ({} does not exist)", file.display()),
    };
    let mut aside: Vec<String> = std::fs::read_dir(dir)
        .map(|entries| {
            entries
                .filter_map(|e| e.ok()?.file_name().into_string().ok())
                .filter(|n| n.starts_with(UNREADABLE))
                .collect()
        })
        .unwrap_or_default();
    aside.sort();
    Ok(if aside.is_empty() {
        saved
    } else {
        format!(
            "{saved}; {} unreadable file(s) moved aside by an earlier start, their poses not loaded: {} (repair and rename one to poses.json, or remove them)",
            aside.len(),
            aside.join(", ")
        )
    })
}

impl Poses {
    /// Loads `poses.json` from `dir` (none yet is an empty set). A file that does not parse is
    /// moved aside as `poses.json.unreadable-<unix time>`, never overwritten, and the console
    /// starts with none.
    pub fn load(dir: &std::path::Path, events: &crate::events::Events) -> Self {
        let file = dir.join(FILE);
        let mut kept = None;
        let poses = match std::fs::read_to_string(&file) {
            Ok(text) => serde_json::from_str(&text).unwrap_or_else(|e| {
                // Its own name each time: an earlier unreadable file is never overwritten.
                let stamp = std::time::SystemTime::now()
                    .duration_since(std::time::UNIX_EPOCH)
                    .map_or(0, |d| d.as_secs());
                let aside = dir.join(format!("{UNREADABLE}{stamp}"));
                let moved = std::fs::rename(&file, &aside);
                events.send(
                    crate::events::Level::Warn,
                    match moved {
                        Ok(()) => format!(
                            "{} does not parse ({e}): moved aside as {}; starting with no poses",
                            file.display(),
                            aside.display()
                        ),
                        Err(m) => {
                            kept = Some(format!("{} does not parse and cannot be moved aside ({m}): it is kept as it is, and no pose is saved until it is moved", file.display()));
                            format!(
                                "{} does not parse ({e}) and cannot be moved aside ({m}): starting with no poses, and saving none over it",
                                file.display()
                            )
                        }
                    },
                );
                BTreeMap::new()
            }),
            Err(_) => BTreeMap::new(),
        };
        Self {
            file,
            poses: Mutex::new(poses),
            kept,
        }
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, BTreeMap<String, Pose>> {
        self.poses.lock().unwrap_or_else(std::sync::PoisonError::into_inner)
    }

    pub fn get(&self, name: &str) -> Option<Pose> {
        self.lock().get(name).copied()
    }

    /// Writes every pose ([`crate::durable::replace`]); the caller holds the poses' lock, so
    /// that two saves never interleave.
    fn save(&self, poses: &BTreeMap<String, Pose>) -> Result<(), ApiError> {
        let fail = |e: std::io::Error| {
            ApiError::new(
                ErrorCode::NotSaved,
                format!("cannot write {}: {e}", self.file.display()),
            )
        };
        if let Some(why) = &self.kept {
            return Err(ApiError::new(ErrorCode::NotSaved, why.clone()));
        }
        let text = serde_json::to_string_pretty(poses).unwrap_or_default() + "\n";
        crate::durable::replace(&self.file, text.as_bytes()).map_err(fail)
    }

    /// Saves or replaces `name`; on a failed write nothing changes.
    pub fn put(&self, name: &str, pose: Pose) -> Result<(), ApiError> {
        let mut poses = self.lock();
        if !poses.contains_key(name) && poses.len() >= MAX_POSES {
            return Err(ApiError::new(
                ErrorCode::TooMany,
                format!("at most {MAX_POSES} poses: remove one first"),
            ));
        }
        let mut next = poses.clone();
        next.insert(name.to_string(), pose);
        self.save(&next)?;
        *poses = next;
        Ok(())
    }

    /// Removes `name`: whether it was there.
    pub fn remove(&self, name: &str) -> Result<bool, ApiError> {
        let mut poses = self.lock();
        if !poses.contains_key(name) {
            return Ok(false);
        }
        let mut next = poses.clone();
        next.remove(name);
        self.save(&next)?;
        *poses = next;
        Ok(true)
    }

    pub fn list(&self) -> Vec<NamedPose> {
        self.lock().iter().map(|(name, p)| named(name, p)).collect()
    }
}

fn named(name: &str, p: &Pose) -> NamedPose {
    NamedPose {
        name: name.to_string(),
        backbone_pa: p.backbone_pa,
        spam_pa: p.spam_pa,
    }
}

/// A name: 1 to 64 letters, digits, `_`, `-` or `.`, not starting with a dot.
fn check_name(name: &str) -> Result<&str, ApiError> {
    let ok = (1..=64).contains(&name.len())
        && !name.starts_with('.')
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | '.'));
    if ok {
        Ok(name)
    } else {
        Err(ApiError::new(
            ErrorCode::InvalidName,
            format!("a pose's name is 1 to 64 letters, digits, '_', '-' or '.' (got {name:?})"),
        ))
    }
}

fn no_pose(name: &str) -> ApiError {
    ApiError::new(ErrorCode::NoPose, format!("no pose named {name:?}"))
}

/// The body of `PUT /api/poses/{name}`: empty (the pose is the setpoints held now).
#[derive(Debug, Deserialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct SavePoseBody {}

#[utoipa::path(get, path = "/api/poses", tag = "poses", security(("bearer" = [])), responses((status = 200, description = "the saved poses, by name", body = Vec<NamedPose>), (status = 401, description = "no or a wrong token", body = ErrorBody)))]
pub async fn list_poses(State(app): State<AppState>) -> Json<Vec<NamedPose>> {
    Json(app.poses.list())
}

#[utoipa::path(get, path = "/api/poses/{name}", tag = "poses", security(("bearer" = [])), params(("name" = String, Path, description = "the pose's name")), responses((status = 200, description = "the pose", body = NamedPose), (status = 401, description = "no or a wrong token", body = ErrorBody), (status = 404, description = "no such pose", body = ErrorBody), (status = 422, description = "not a valid name", body = ErrorBody)))]
pub async fn get_pose(State(app): State<AppState>, Path(name): Path<String>) -> Result<Json<NamedPose>, ApiError> {
    let name = check_name(&name)?;
    app.poses
        .get(name)
        .map(|p| Json(named(name, &p)))
        .ok_or_else(|| no_pose(name))
}

#[utoipa::path(put, path = "/api/poses/{name}", tag = "poses", security(("bearer" = [])), params(("name" = String, Path, description = "the pose's name")), request_body = SavePoseBody, responses((status = 200, description = "saved: the setpoints held now", body = NamedPose), (status = 401, description = "no or a wrong token", body = ErrorBody), (status = 422, description = "not a valid name, or too many poses", body = ErrorBody), (status = 507, description = "the file could not be written", body = ErrorBody)))]
pub async fn put_pose(
    State(app): State<AppState>,
    Path(name): Path<String>,
    body: Result<Json<SavePoseBody>, JsonRejection>,
) -> Result<Json<NamedPose>, ApiError> {
    let Json(SavePoseBody {}) = body?;
    let name = check_name(&name)?;
    let sp = app.shared.setpoints.load().0;
    let pose = Pose {
        backbone_pa: sp.backbone_pa,
        spam_pa: sp.spam_pa,
    };
    app.poses.put(name, pose)?;
    app.event(
        Level::Info,
        format!(
            "pose {name:?} saved: backbone {:.0} Pa, sPAMs {:.0?} Pa",
            pose.backbone_pa, pose.spam_pa
        ),
    );
    Ok(Json(named(name, &pose)))
}

#[utoipa::path(delete, path = "/api/poses/{name}", tag = "poses", security(("bearer" = [])), params(("name" = String, Path, description = "the pose's name")), responses((status = 200, description = "removed", body = PoseRemoved), (status = 401, description = "no or a wrong token", body = ErrorBody), (status = 404, description = "no such pose", body = ErrorBody), (status = 422, description = "not a valid name", body = ErrorBody)))]
pub async fn delete_pose(State(app): State<AppState>, Path(name): Path<String>) -> Result<Json<PoseRemoved>, ApiError> {
    let name = check_name(&name)?;
    if !app.poses.remove(name)? {
        return Err(no_pose(name));
    }
    app.event(Level::Info, format!("pose {name:?} removed"));
    Ok(Json(PoseRemoved {
        removed: name.to_string(),
    }))
}

#[utoipa::path(post, path = "/api/poses/{name}/apply", tag = "poses", security(("bearer" = [])), params(("name" = String, Path, description = "the pose's name")), responses((status = 200, description = "the pose's name and the setpoints set", body = NamedPose), (status = 401, description = "no or a wrong token", body = ErrorBody), (status = 404, description = "no such pose", body = ErrorBody), (status = 422, description = "not a valid name, or a pose beyond the limits configured now", body = ErrorBody)))]
pub async fn apply_pose(State(app): State<AppState>, Path(name): Path<String>) -> Result<Json<NamedPose>, ApiError> {
    let name = check_name(&name)?;
    let pose = app.poses.get(name).ok_or_else(|| no_pose(name))?;
    // Saved under other limits, perhaps: checked as any setpoint is.
    super::check_limit_setpoints(&app, Some(pose.backbone_pa), Some(pose.spam_pa))?;
    let sp = super::apply_setpoints(&app, Some(pose.backbone_pa), Some(pose.spam_pa));
    app.event(Level::Info, format!("went to pose {name:?}"));
    Ok(Json(NamedPose {
        name: name.to_string(),
        backbone_pa: sp.backbone_pa,
        spam_pa: sp.spam_pa,
    }))
}
