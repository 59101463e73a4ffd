//! Recordings under the console: a full disk, pruning, the list, downloads, markers, links.

use super::*;

/// Old recordings are pruned to `server.recordings_keep_gb`, oldest first; a disk with less
/// than `server.recordings_min_free_mb` free stops the recording (an event, a fault entry for
/// the banner) and never the loop, and the file it leaves is complete.
#[test]
fn a_full_disk_stops_the_recording_not_the_loop_and_old_recordings_are_pruned() {
    let dir = std::env::temp_dir().join(format!("softarm-disk-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    // Three old recordings of 400 kB, oldest first.
    let old: Vec<_> = (0..3).map(|i| dir.join(format!("softarm-old-{i}.rrd"))).collect();
    for (i, path) in old.iter().enumerate() {
        std::fs::write(path, vec![0u8; 400_000]).unwrap();
        let age = std::time::SystemTime::now() - std::time::Duration::from_secs(3600 * (3 - i as u64));
        std::fs::File::options()
            .write(true)
            .open(path)
            .unwrap()
            .set_modified(age)
            .unwrap();
    }
    // Keep 1 MB; "full" below a petabyte free, which this disk is.
    let config = dir.join("disk.toml");
    std::fs::write(
        &config,
        "[server]\nrecordings_keep_gb = 0.001\nrecordings_min_free_mb = 1e9\n",
    )
    .unwrap();
    let record = dir.join("recordings");
    std::fs::create_dir_all(&record).unwrap();
    for path in &old {
        std::fs::rename(path, record.join(path.file_name().unwrap())).unwrap();
    }
    let mut console = Console::with_args(
        &[
            "--record",
            record.to_str().unwrap(),
            "--config",
            config.to_str().unwrap(),
        ],
        "tok-0123456789ab",
    );
    let addr = console.addr.clone();
    wait_for_state(&addr);
    let names: Vec<String> = std::fs::read_dir(&record)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .collect();
    assert!(
        !names.contains(&"softarm-old-0.rrd".to_string()),
        "the oldest is pruned: {names:?}"
    );
    assert!(
        names.contains(&"softarm-old-1.rrd".to_string()) && names.contains(&"softarm-old-2.rrd".to_string()),
        "the newer ones stay: {names:?}"
    );

    let s = wait_until(&addr, 20.0, |s| {
        s["faults"]
            .as_array()
            .is_some_and(|f| f.iter().any(|f| f["code"] == "recorder"))
    });
    let fault = s["faults"]
        .as_array()
        .unwrap()
        .iter()
        .find(|f| f["code"] == "recorder")
        .unwrap()
        .clone();
    assert!(
        fault["message"].as_str().unwrap().contains("recording stopped"),
        "{fault}"
    );
    assert_ne!(s["mode"], "fault", "the robot runs on: {s}");
    let cycles = |addr: &str| {
        let (_, body) = request(addr, "GET", "/api/diagnostics", Some("tok-0123456789ab"), None);
        let d: serde_json::Value = serde_json::from_str(body.trim()).unwrap();
        (d["loop"]["cycles"].as_u64().unwrap(), d["recorder"]["stopped"].clone())
    };
    let (before, stopped) = cycles(&addr);
    assert!(
        stopped.as_str().is_some_and(|w| w.contains("recordings_min_free_mb")),
        "{stopped}"
    );
    std::thread::sleep(std::time::Duration::from_millis(500));
    assert!(cycles(&addr).0 > before, "the loop runs on");
    let (status, _) = request(
        &addr,
        "PUT",
        "/api/setpoints",
        Some("tok-0123456789ab"),
        Some(r#"{"spam_pa":[3000,0,0]}"#),
    );
    assert_eq!(status, 200, "and takes commands");
    assert!(console.stop("-TERM").success());
    let file = std::fs::read_dir(&record)
        .unwrap()
        .map(|e| e.unwrap().path())
        .find(|p| !p.to_string_lossy().contains("softarm-old"))
        .unwrap();
    verify(&file).unwrap();
    let _ = std::fs::remove_dir_all(&dir);
}

/// Recordings from the console: listed (the live one marked), downloaded with the token or
/// through a viewer link without it, annotated with an operator's note that lands in `events`,
/// and laid out by a blueprint the file carries; rerun's web viewer is served at /viewer/.
#[test]
fn recordings_are_listed_downloaded_annotated_and_carry_their_layout() {
    let dir = std::env::temp_dir().join(format!("softarm-recordings-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut console = start(&dir);
    let addr = console.addr.clone();
    wait_for_state(&addr);
    std::thread::sleep(std::time::Duration::from_millis(1500));
    let (status, body) = request(&addr, "GET", "/api/recordings", Some("tok-0123456789ab"), None);
    let list: serde_json::Value = serde_json::from_str(body.trim()).unwrap();
    assert_eq!(status, 200, "{body}");
    let live = &list[0];
    assert_eq!(
        (list.as_array().unwrap().len(), live["live"].as_bool()),
        (1, Some(true)),
        "{list}"
    );
    assert!(
        live["bytes"].as_u64().unwrap() > 0 && live["duration_s"].as_f64().unwrap() >= 1.0,
        "{list}"
    );
    let name = live["name"].as_str().unwrap().to_string();

    assert_eq!(
        request(
            &addr,
            "POST",
            "/api/recordings/marker",
            Some("tok-0123456789ab"),
            Some(r#"{"text": "lid seated on the mat"}"#)
        )
        .0,
        200
    );
    // Control characters are refused, as the schema's pattern says: C0, DEL and C1
    // (schemathesis found "\u009b" accepted). The schema's maxLength counts the note as sent,
    // spaces around it included (schemathesis found 500 characters and a space accepted).
    let padded = format!(r#"{{"text": "{}\u00a0"}}"#, "x".repeat(500));
    for bad in [
        padded.as_str(),
        r#"{"text": "   "}"#,
        r#"{"text": ""}"#,
        r#"{"note": "x"}"#,
        r#"{"text": "lid\u009b seated"}"#,
        r#"{"text": "a\nb"}"#,
        r#"{"text": "\u007f"}"#,
    ] {
        assert_eq!(
            request(
                &addr,
                "POST",
                "/api/recordings/marker",
                Some("tok-0123456789ab"),
                Some(bad)
            )
            .0,
            422,
            "{bad}"
        );
    }
    assert_eq!(
        request(
            &addr,
            "GET",
            "/api/recordings/nothing.rrd",
            Some("tok-0123456789ab"),
            None
        )
        .0,
        404
    );
    assert_eq!(
        request(
            &addr,
            "GET",
            "/api/recordings/..%2Fsecret.rrd",
            Some("tok-0123456789ab"),
            None
        )
        .0,
        404
    );
    assert_eq!(
        request(&addr, "GET", &format!("/api/recordings/{name}"), None, None).0,
        401
    );
    let (status, bytes) = request(
        &addr,
        "GET",
        &format!("/api/recordings/{name}"),
        Some("tok-0123456789ab"),
        None,
    );
    assert!(
        status == 200 && bytes.starts_with("RRF2") && bytes.len() > 1000,
        "{status}: {} bytes",
        bytes.len()
    );

    // A viewer link opens that one file, without the token.
    let (status, body) = request(
        &addr,
        "POST",
        &format!("/api/recordings/{name}/link"),
        Some("tok-0123456789ab"),
        None,
    );
    assert_eq!(status, 200, "{body}");
    let url = serde_json::from_str::<serde_json::Value>(body.trim()).unwrap()["url"]
        .as_str()
        .unwrap()
        .to_string();
    let (status, bytes) = request(&addr, "GET", &url, None, None);
    assert!(status == 200 && bytes.starts_with("RRF2"), "{status}");
    assert_eq!(
        request(&addr, "GET", &url.replace(&name, "other.rrd"), None, None).0,
        404
    );
    assert_eq!(request(&addr, "GET", &format!("/files/00ff/{name}"), None, None).0, 404);
    let (status, page) = request(&addr, "GET", "/viewer/", None, None);
    assert!(status == 200 && page.contains("re_viewer"), "{status}");
    assert_eq!(request(&addr, "GET", "/viewer/re_viewer.js", None, None).0, 200);

    // Stopped: the file verifies, holds the note in events, and carries the blueprint.
    assert!(console.stop("-INT").success());
    let file = dir.join(&name);
    verify(&file).unwrap();
    let events = Command::new(RERUN)
        .args(["rrd", "print", "-vvv", "--entity", "/events"])
        .arg(&file)
        .env("RERUN_ANALYTICS", "false")
        .output()
        .unwrap();
    assert!(
        String::from_utf8_lossy(&events.stdout).contains("operator note: lid seated on the mat"),
        "the note is not in /events"
    );
    let all = Command::new(RERUN)
        .args(["rrd", "print", "-v"])
        .arg(&file)
        .env("RERUN_ANALYTICS", "false")
        .output()
        .unwrap();
    let all = String::from_utf8_lossy(&all.stdout);
    assert!(
        all.to_lowercase().contains("blueprint"),
        "no blueprint store in the file: {}",
        &all[..all.len().min(2000)]
    );
    let _ = std::fs::remove_dir_all(&dir);
}
