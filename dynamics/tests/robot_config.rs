//! The robot TOML (`dynamics::load_robot`): what URDF has no field for
//! (armature), and the payload and gravity to start with; bad values refused
//! naming them.

use std::path::PathBuf;

use dynamics::{load_robot, Payload};

fn write(name: &str, body: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("dynamics-config-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, body).unwrap();
    p
}

fn urdf() -> String {
    concat!(env!("CARGO_MANIFEST_DIR"), "/../robots/paper.urdf").to_string()
}

#[test]
fn armature_payload_and_gravity_come_from_the_toml() {
    let p = write(
        "paper.toml",
        &format!(
            "urdf = {:?}\ntip = \"tip\"\narmature = [0.625, 0.625]\ngravity = [0.0, 0.0, -9.8]\n\
             [payload]\nmass = 2.0\ncom = [0.0, 0.0, 0.01]\n",
            urdf()
        ),
    );
    let m = load_robot(&p).unwrap();
    assert_eq!(m.armature(), &[0.625, 0.625]);
    assert_eq!(m.gravity().z, -9.8);
    assert_eq!(
        *m.payload(),
        Payload::point(2.0, nalgebra::Vector3::new(0.0, 0.0, 0.01))
    );
    assert_eq!(m.tip_link(), "tip");
}

#[test]
fn bad_values_are_refused_naming_them() {
    let cases = [
        (
            "unknown.toml",
            format!("urdf = {:?}\narmatur = [0.1, 0.1]\n", urdf()),
            "armatur",
        ),
        (
            "short.toml",
            format!("urdf = {:?}\narmature = [0.1]\n", urdf()),
            "1 values given, the model has 2",
        ),
        (
            "negative.toml",
            format!("urdf = {:?}\narmature = [0.1, -0.1]\n", urdf()),
            "joint2 = -0.1",
        ),
        (
            "payload.toml",
            format!("urdf = {:?}\n[payload]\nmass = -3.0\n", urdf()),
            "negative mass -3",
        ),
        (
            "gravity.toml",
            format!("urdf = {:?}\ngravity = [0.0, 0.0, nan]\n", urdf()),
            "gravity",
        ),
        (
            "missing.toml",
            "urdf = \"nowhere.urdf\"\n".to_string(),
            "nowhere.urdf",
        ),
    ];
    for (name, body, want) in cases {
        let e = load_robot(write(name, &body)).unwrap_err().to_string();
        assert!(e.contains(want), "{name}: {e}");
        assert!(e.contains(name), "{name}: the file is not named: {e}");
    }
}
