//! `examples/pick_and_place.py` (paper Fig. 12), run as a user would run it: against
//! `softarm serve` on the simulator, through the REST API only. It must move the box onto the
//! place mat, which it checks itself from `/api/sim/objects`; this test checks the same again,
//! and that the script's failures are non-zero exits.
#![allow(clippy::unwrap_used)]

mod support;

use std::process::{Command, Output};
use support::{request, Console, ROOT};

fn script(url: &str, token: Option<&str>, extra: &[&str]) -> Output {
    let mut cmd = Command::new("python3");
    cmd.arg("examples/pick_and_place.py")
        .args(["--url", url])
        .args(extra)
        .current_dir(ROOT)
        .env_remove("SOFTARM_TOKEN");
    if let Some(t) = token {
        cmd.env("SOFTARM_TOKEN", t);
    }
    cmd.output().unwrap()
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn get(c: &Console, path: &str) -> serde_json::Value {
    let (status, body) = request(&c.addr, "GET", path, Some("pick-token-01234"), None);
    assert_eq!(status, 200, "GET {path}: {body}");
    serde_json::from_str(&body).unwrap()
}

#[test]
fn the_example_moves_the_box_onto_the_place_mat() {
    let console = Console::start("pick-token-01234");
    let objects = |c: &Console| get(c, "/api/sim/objects");
    let position = |all: &serde_json::Value, name: &str| -> [f64; 3] {
        let o = all.as_array().unwrap().iter().find(|o| o["name"] == name).unwrap();
        std::array::from_fn(|i| o["position_m"][i].as_f64().unwrap())
    };
    // The objects come with the camera's frames: wait for the first.
    let mut before = objects(&console);
    for _ in 0..100 {
        if before.as_array().is_some_and(|a| !a.is_empty()) {
            break;
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
        before = objects(&console);
    }
    let (box0, mat) = (position(&before, "box"), position(&before, "place"));
    assert!(
        (box0[0] - mat[0]).hypot(box0[1] - mat[1]) > 0.1,
        "the box starts away from the mat"
    );

    let run = script(&console.url, Some("pick-token-01234"), &[]);
    assert!(run.status.success(), "the script failed:\n{}", text(&run));
    let after = objects(&console);
    let placed = position(&after, "box");
    let state = get(&console, "/api/state");
    assert_eq!(state["gripper"]["holding"], false);
    assert!(
        (placed[0] - mat[0]).hypot(placed[1] - mat[1]) < 0.04,
        "the box is on the mat: {placed:?} against {mat:?}\n{}",
        text(&run)
    );
    assert!(
        (placed[2] - box0[2]).abs() < 0.005,
        "and rests on the table top: {placed:?}"
    );

    // Failures are non-zero exits with a one-line reason.
    let no_token = script(&console.url, None, &[]);
    assert_eq!(no_token.status.code(), Some(2), "{}", text(&no_token));
    let wrong_token = script(&console.url, Some("wrong"), &[]);
    assert_eq!(wrong_token.status.code(), Some(2), "{}", text(&wrong_token));
    // The script held the control lease for its run and gave it back.
    assert!(
        text(&run).contains("control: taken as pick_and_place.py"),
        "{}",
        text(&run)
    );
    assert!(get(&console, "/api/control")["holder"].is_null());
    // While someone else holds control, the script does not start, unless told to take it.
    let (status, body) = request(
        &console.addr,
        "POST",
        "/api/control",
        Some("pick-token-01234"),
        Some(r#"{"client": "the operator's page"}"#),
    );
    assert_eq!(status, 200, "{body}");
    let refused = script(&console.url, Some("pick-token-01234"), &[]);
    assert_eq!(refused.status.code(), Some(1), "{}", text(&refused));
    assert!(
        text(&refused).contains("cannot take control") && text(&refused).contains("the operator's page"),
        "{}",
        text(&refused)
    );
    let no_such_box = script(
        &console.url,
        Some("pick-token-01234"),
        &["--box-color", "magenta", "--force-control"],
    );
    assert_eq!(no_such_box.status.code(), Some(1), "{}", text(&no_such_box));
    assert!(
        text(&no_such_box).contains("no magenta feature in view"),
        "{}",
        text(&no_such_box)
    );
    assert!(
        get(&console, "/api/control")["holder"].is_null(),
        "a failed run gives control back too"
    );
}
