//! `armctl foxglove` through the real processes: a WebSocket client that
//! speaks the Foxglove protocol sees the channels
//! advertised with our schema names, subscribes to `/telemetry` and gets at
//! least 100 live messages of it; SIGINT stops the bridge cleanly.

use std::net::TcpStream;
use std::time::{Duration, Instant};

use serde_json::{json, Value};
use system_tests::*;
use tungstenite::client::IntoClientRequest;
use tungstenite::stream::MaybeTlsStream;
use tungstenite::{Message, WebSocket};

/// The subprotocol the foxglove crate's server (0.30) speaks: the JSON
/// advertise with inline schemas (it refuses the older
/// `foxglove.websocket.v1` name; `foxglove.sdk.v1.1` sends schema tables).
const SUBPROTOCOL: &str = "foxglove.sdk.v1";

/// Reads one frame, or panics at the deadline (the socket has a read timeout).
fn next(ws: &mut WebSocket<MaybeTlsStream<TcpStream>>, deadline: Instant, what: &str) -> Message {
    loop {
        assert!(Instant::now() < deadline, "timed out waiting for {what}");
        match ws.read() {
            Ok(m) => return m,
            Err(tungstenite::Error::Io(e))
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::WouldBlock | std::io::ErrorKind::TimedOut
                ) => {}
            Err(e) => panic!("{what}: {e}"),
        }
    }
}

#[test]
fn a_foxglove_client_subscribes_to_telemetry_and_gets_live_messages_with_our_schema() {
    let test = "foxglove-live";
    let dir = Scratch::new(test);
    let ns = namespace(test);
    // Realtime until this test stops it (it lasts as long as the test's steps).
    let mut sys = system_builder(&ns, &dir)
        .mode(launcher::Mode::Realtime)
        .duration(0.0)
        .args(launcher::Process::Controller, ["--status-interval", "0"])
        .spawn()
        .unwrap_or_else(|e| panic!("start: {e}"));
    wait_for("tick 100", Duration::from_secs(30), || tick_of(&ns) > 100);

    let mut bridge = Proc::spawn(
        "armctl",
        &["foxglove", "--namespace", &ns, "--port", "0"].map(String::from),
        dir.path("foxglove.log"),
    );
    let port_of = |text: &str| -> Option<u16> {
        text.split("ws://127.0.0.1:")
            .nth(1)
            .and_then(|r| r.split(|c: char| !c.is_ascii_digit()).next())
            .and_then(|p| p.parse().ok())
    };
    wait_for("the bridge's port", Duration::from_secs(30), || {
        port_of(&bridge.log_text()).is_some() || !bridge.alive()
    });
    let port =
        port_of(&bridge.log_text()).unwrap_or_else(|| panic!("no port: {}", bridge.log_text()));

    let mut req = format!("ws://127.0.0.1:{port}")
        .into_client_request()
        .unwrap();
    req.headers_mut()
        .insert("Sec-WebSocket-Protocol", SUBPROTOCOL.parse().unwrap());
    let (mut ws, resp) = tungstenite::connect(req).expect("connect to the bridge");
    assert_eq!(resp.headers()["Sec-WebSocket-Protocol"], SUBPROTOCOL);
    if let MaybeTlsStream::Plain(s) = ws.get_mut() {
        s.set_read_timeout(Some(Duration::from_millis(200)))
            .unwrap();
    }
    let deadline = Instant::now() + Duration::from_secs(60);

    // The advertisement: every channel with its schema and encoding.
    let mut channels: Vec<Value> = Vec::new();
    while !channels.iter().any(|c| c["topic"] == "/events") {
        if let Message::Text(t) = next(&mut ws, deadline, "advertise") {
            let v: Value = serde_json::from_str(&t).unwrap();
            if v["op"] == "advertise" {
                channels.extend(v["channels"].as_array().unwrap().iter().cloned());
            }
        }
    }
    let ch = |topic: &str| {
        channels
            .iter()
            .find(|c| c["topic"] == topic)
            .unwrap_or_else(|| panic!("{topic} not advertised: {channels:?}"))
            .clone()
    };
    let tel = ch("/telemetry");
    assert_eq!(tel["schemaName"], "arm.LoopTelemetry");
    assert_eq!(tel["encoding"], "json");
    assert_eq!(ch("/joint_states")["schemaName"], "foxglove.JointStates");
    assert_eq!(ch("/events")["schemaName"], "arm.ControlEvent");

    // docs/foxglove-layout.json plots fields the channels have.
    let layout: Value = serde_json::from_str(
        &std::fs::read_to_string(
            std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../docs/foxglove-layout.json"),
        )
        .unwrap(),
    )
    .unwrap();
    for panel in layout["configById"].as_object().unwrap().values() {
        let mut paths: Vec<String> = panel["paths"]
            .as_array()
            .map(|v| {
                v.iter()
                    .map(|p| p["value"].as_str().unwrap().to_string())
                    .collect()
            })
            .unwrap_or_default();
        paths.extend(panel["topicPath"].as_str().map(String::from));
        for p in paths {
            let (topic, field) = p.split_once('.').unwrap_or((&p, ""));
            let c = ch(topic);
            let field = field.split(['[', '.']).next().unwrap();
            if !field.is_empty() {
                let schema: Value = serde_json::from_str(c["schema"].as_str().unwrap()).unwrap();
                assert!(
                    schema["properties"].get(field).is_some(),
                    "layout path {p}: {topic} has no field {field}"
                );
            }
        }
    }

    let sub = json!({"op": "subscribe", "subscriptions": [{"id": 7, "channelId": tel["id"]}]});
    ws.send(Message::Text(sub.to_string().into())).unwrap();
    // messageData: opcode 1, subscription id (u32 LE), log time (u64 LE), payload.
    let mut ticks: Vec<u64> = Vec::new();
    while ticks.len() < 100 {
        if let Message::Binary(b) = next(&mut ws, deadline, "messageData") {
            assert_eq!(b[0], 1, "opcode");
            assert_eq!(u32::from_le_bytes(b[1..5].try_into().unwrap()), 7);
            let v: Value = serde_json::from_slice(&b[13..]).expect("a JSON telemetry record");
            assert!(v["e"].is_array() && v["tau"].is_array(), "{v}");
            ticks.push(v["tick"].as_u64().unwrap());
        }
    }
    assert!(ticks.windows(2).all(|w| w[0] < w[1]), "live ticks in order");
    let _ = ws.close(None);

    bridge.signal(libc::SIGINT);
    let status = bridge.wait_ok(Duration::from_secs(10));
    let rest = bridge.log_text();
    assert!(status.success(), "{status}: {rest}");
    assert!(rest.contains("stopped by SIGINT"), "{rest}");
    // The system, stopped by request, in order.
    let killed = sys.stop();
    assert!(killed.is_empty(), "killed: {killed:?}");
    let c = sys.summary(launcher::Process::Controller).unwrap();
    assert_eq!(c["exit"], "SIGTERM", "{c}");
    sys.cleanup().unwrap();
}
