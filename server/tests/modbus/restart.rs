//! After kill -9, the next start: the safe outputs before anything else, and no inlet opened.

use super::*;

#[test]
fn after_kill_9_the_next_start_closes_the_open_inlet_before_anything_else() {
    let _serial = serial();
    let dir = scratch("kill9");
    // A slow fill, so that the PI holds the inlet wide open for a good second (a fast plant
    // overtakes the setpoint ramp, and the inlet may be shut at the moment of the kill).
    let port = free_port();
    let plant = Plant::start(&dir, &["--port", &port.to_string(), "--fill-per-s", "0.3"]);
    let rig = overlay(&dir, &tcp_rig(port));
    let inlet = |p: &Value| p["valve_v"]["30000"].as_f64().unwrap();
    {
        let mut console = Console::start(&rig);
        let (status, body) = console.send("PUT", "/api/setpoints", r#"{"spam_pa": [15000, 0, 0]}"#);
        assert_eq!(status, 200, "{body}");
        let t = Instant::now();
        while inlet(&plant.read().unwrap()) < 1.0 {
            assert!(
                t.elapsed() < Duration::from_secs(20),
                "the inlet never opened: {}",
                plant.read().unwrap()
            );
            std::thread::sleep(Duration::from_millis(10));
        }
        console.0.stop("-KILL");
    }
    // The dead master's last request, sent before the kill, may still be on its way: the plant
    // serves it once it has read it (later on a busy machine). Wait until the plant has closed
    // that connection, so that nothing of the dead master's lands after the next start's.
    let t = Instant::now();
    while plant.read_fresh()["connections"] != 0 {
        assert!(
            t.elapsed() < Duration::from_secs(10),
            "the plant still holds the killed console's connection: {}",
            plant.read().unwrap()
        );
    }
    let killed = plant.read_fresh();
    std::thread::sleep(Duration::from_millis(300));
    let p = plant.read_fresh();
    assert!(
        inlet(&p) > 1.0,
        "a DAQ keeps its last outputs when its master dies: {p}"
    );
    assert_eq!(
        p["valve_v"], killed["valve_v"],
        "nothing changed the outputs after the kill"
    );

    // The next start: the URL is printed only after the safe outputs are written. Its loop
    // takes over at once, so what the plant holds a moment later is the loop's; what the start
    // must have done is in the order of its writes.
    let before: Vec<String> = killed["first_writes"].as_object().unwrap().keys().cloned().collect();
    let console = Console::start(&rig);
    std::thread::sleep(Duration::from_secs(1));
    let p = plant.read_fresh();
    let firsts = p["first_writes"].as_object().unwrap();
    // Its connections: more than one if the start tried the plant again, or a starved plant
    // answered late and the link was opened afresh.
    let new: Vec<&String> = firsts.keys().filter(|c| !before.contains(c)).collect();
    assert!(!new.is_empty(), "the new console wrote nothing: {p}");
    let words = |c: &String| -> Vec<(u64, Vec<u64>)> {
        firsts[c]
            .as_array()
            .unwrap()
            .iter()
            .map(|w| {
                let words = w[1].as_array().unwrap().iter().map(|v| v.as_u64().unwrap()).collect();
                (w[0].as_u64().unwrap(), words)
            })
            .collect()
    };
    // On each, the safe outputs before any other valve values: every inlet shut, every exhaust
    // open (float32 words: 10 V on the TDACs, 5 V on DAC1).
    let safe = |a: u64| -> Vec<u64> {
        if a == 1000 {
            vec![0, 0, 16544, 0]
        } else {
            vec![0, 0, 16672, 0, 0, 0, 16672, 0, 0, 0, 16672, 0]
        }
    };
    for c in &new {
        let writes = words(c);
        for block in [1000, 30000] {
            if let Some((_, first)) = writes.iter().find(|(a, _)| *a == block) {
                assert_eq!(first, &safe(block), "{c}: the safe outputs first ({block}): {writes:?}");
            }
        }
    }
    // The start's own connection arms the T7's watchdog (u32 1 at 61600, 61604, 61620) before
    // it writes any valve.
    let started = new
        .iter()
        .map(|c| words(c))
        .find(|w| w.iter().any(|(a, _)| *a == 61620))
        .unwrap_or_else(|| panic!("the new console armed no watchdog: {p}"));
    let first_valves = started.iter().position(|(a, _)| *a == 1000 || *a == 30000);
    let armed = started.iter().position(|(a, w)| *a == 61620 && w == &[0, 1]);
    assert!(
        armed.is_some() && first_valves.is_none_or(|v| armed < Some(v)),
        "the watchdog first: {started:?}"
    );
    assert_eq!(p["watchdog"], serde_json::json!([0, 1, 0, 1, 0, 1]), "{p}");
    // With every setpoint at zero, nothing the new console wrote opened an inlet (a derivative
    // kick from a loop catching up once did, for a fifth of a second).
    for c in new {
        assert_eq!(p["inlet_openings"][c], 0, "the new console opened an inlet: {p}");
    }
    assert_eq!(inlet(&p), 0.0, "{p}");
    drop(console);
}
