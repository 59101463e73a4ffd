//! The sim backend's observer curves: identified at start when the config gives none, kept in
//! `server.data_dir` for the next start of the same config, and said in the diagnostics.

use super::*;

/// What a console of these config files says of its observer's curves once the loop has
/// published what the observer knows, and how many fill bins sPAM 1's curve has then.
fn curves_at_start(configs: &[&str]) -> (Value, usize) {
    let mut args = vec!["--no-record"];
    for c in configs {
        args.extend(["--config", c]);
    }
    let console = support::Console::with_args(&args, "curves-at-start-01");
    let diagnostics = || {
        let (status, body) = support::request(
            &console.addr,
            "GET",
            "/api/diagnostics",
            Some("curves-at-start-01"),
            None,
        );
        assert_eq!(status, 200, "{body}");
        serde_json::from_str::<Value>(&body).unwrap()
    };
    // The loop publishes the observer's models with its statistics, once a second.
    let mut d = diagnostics();
    let t = std::time::Instant::now();
    while d["loop"]["cycles"].as_u64().unwrap_or(0) < 1500 && t.elapsed().as_secs() < 30 {
        std::thread::sleep(std::time::Duration::from_millis(200));
        d = diagnostics();
    }
    let learned = d["observer"]["spam1"]["fill"]
        .as_array()
        .map_or(0, |bins| bins.iter().filter(|b| !b.is_null()).count());
    (d["observer_curves"].clone(), learned)
}

#[test]
fn the_sim_backend_identifies_the_observer_at_start_and_the_next_start_reads_it_back() {
    let dir = scratch("curves-at-start-01");
    let data = dir.join("data");
    let overlay = |name: &str, body: String| {
        let path = dir.join(name);
        std::fs::write(&path, body).unwrap();
        path.to_str().unwrap().to_string()
    };
    let fresh = overlay("data.toml", format!("[server]\ndata_dir = \"{}\"\n", data.display()));

    // A data directory that has never seen this config: identified now, before the loop starts,
    // so the observer knows the curves before anything has moved.
    let (first, learned) = curves_at_start(&[&fresh]);
    assert_eq!(first["origin"], "identified", "{first}");
    assert_eq!(first["cached"], false, "{first}");
    assert!(first["took_s"].as_f64().unwrap() > 0.0, "{first}");
    let path = PathBuf::from(first["path"].as_str().unwrap());
    assert!(path.starts_with(data.join("observer-curves")), "{first}");
    let kept: Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    assert_eq!(kept["format"], "softarm observer curves 1");
    assert!(learned >= 20, "sPAM 1's fill curve at start: {learned} bins");

    // The next start of the same config reads them back.
    let (second, learned) = curves_at_start(&[&fresh]);
    assert_eq!(second["origin"], "identified", "{second}");
    assert_eq!(second["cached"], true, "{second}");
    assert_eq!(second["path"], first["path"]);
    assert!(learned >= 20, "{learned}");

    // A kept file that no longer reads is identified again, and replaced.
    std::fs::write(&path, "{\"format\": \"softarm observer curves 1\", \"backbone\": ").unwrap();
    let (again, _) = curves_at_start(&[&fresh]);
    assert_eq!(again["cached"], false, "{again}");
    serde_json::from_str::<Value>(&std::fs::read_to_string(&path).unwrap()).unwrap();

    // Another config is another identification, kept beside the first.
    let other = overlay("other.toml", "[control]\nobserver_floor_pa = 1200.0\n".to_string());
    let (third, _) = curves_at_start(&[&fresh, &other]);
    assert_eq!(third["cached"], false, "{third}");
    assert_ne!(third["path"], first["path"]);
    assert!(path.exists());

    // Off: the observer learns in use, from nothing, and the diagnostics say why.
    let off = overlay(
        "off.toml",
        "[control]\nobserver_identify_at_start = false\n".to_string(),
    );
    let (missing, learned) = curves_at_start(&[&fresh, &off]);
    assert_eq!(missing["origin"], "missing", "{missing}");
    assert!(
        missing["why"].as_str().unwrap().contains("observer_identify_at_start"),
        "{missing}"
    );
    assert!(learned < 20, "{learned}");

    // Given a file, the console loads it and identifies nothing.
    let given = overlay(
        "given.toml",
        format!("[control]\nobserver_curves = \"{}\"\n", path.display()),
    );
    let (loaded, learned) = curves_at_start(&[&fresh, &given]);
    assert_eq!(loaded["origin"], "loaded", "{loaded}");
    assert_eq!(loaded["path"], path.display().to_string());
    assert!(learned >= 20, "{learned}");
    let _ = std::fs::remove_dir_all(&dir);
}
