//! Files the console rewrites whole (the named poses, the saved settings): written so that a
//! crash, a power cut or a full disk leaves the old file or the new one, never a torn one.

use std::io::Write as _;
use std::path::Path;

/// Replaces `path` with `bytes`: written to a temporary file beside it, fsynced, renamed over
/// `path`, then the directory fsynced (so that the rename itself survives a power cut). On any
/// error before the rename the old file is untouched and the temporary file is removed. The file
/// is its owner's alone (mode 0600): these hold the operator's poses, settings and token.
pub fn replace(path: &Path, bytes: &[u8]) -> std::io::Result<()> {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d,
        _ => Path::new("."),
    };
    let name = path
        .file_name()
        .ok_or_else(|| std::io::Error::other(format!("{} is not a file's path", path.display())))?;
    std::fs::create_dir_all(dir)?;
    // The process's own temporary file: two consoles sharing a data directory never write one.
    let tmp = dir.join(format!(".{}.{}.tmp", name.to_string_lossy(), std::process::id()));
    let written = (|| {
        use std::os::unix::fs::OpenOptionsExt as _;
        let mut file = std::fs::OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(true)
            .mode(0o600)
            .open(&tmp)?;
        file.write_all(bytes)?;
        file.sync_all()?;
        drop(file);
        std::fs::rename(&tmp, path)
    })();
    if let Err(e) = written {
        let _ = std::fs::remove_file(&tmp);
        return Err(e);
    }
    std::fs::File::open(dir)?.sync_all()
}

#[cfg(test)]
mod tests {
    use super::replace;

    #[test]
    fn a_write_that_fails_before_its_rename_leaves_the_old_file_whole() {
        let dir = std::env::temp_dir().join(format!("softarm-durable-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("poses.json");
        replace(&file, b"{\"old\": 1}\n").unwrap();
        assert_eq!(std::fs::read_to_string(&file).unwrap(), "{\"old\": 1}\n");
        // The write fails before the rename: the temporary file's name is taken by a directory
        // (as a full disk or a dead drive fails it at its create, write or fsync).
        let tmp = dir.join(format!(".poses.json.{}.tmp", std::process::id()));
        std::fs::create_dir_all(tmp.join("in the way")).unwrap();
        assert!(replace(&file, b"{\"new\": 2}\n").is_err());
        assert_eq!(std::fs::read_to_string(&file).unwrap(), "{\"old\": 1}\n");
        std::fs::remove_dir_all(&tmp).unwrap();
        // Once the way is clear, the new content replaces the old whole, and no temporary is left.
        replace(&file, b"{\"new\": 2}\n").unwrap();
        assert_eq!(std::fs::read_to_string(&file).unwrap(), "{\"new\": 2}\n");
        assert!(!tmp.exists());
        let _ = std::fs::remove_dir_all(&dir);
    }
}
