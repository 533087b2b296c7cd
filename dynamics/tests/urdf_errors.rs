//! What the URDF reader accepts and refuses, each refusal naming the joint or
//! link at fault.

use dynamics::{from_urdf_str, ChainSpec, InertiaError, JointKind, ModelError};

fn link(name: &str, mass: f64, i: [f64; 6]) -> String {
    let [xx, xy, xz, yy, yz, zz] = i;
    format!(
        r#"<link name="{name}"><inertial><origin xyz="0 0 0.1"/><mass value="{mass}"/>
        <inertia ixx="{xx}" ixy="{xy}" ixz="{xz}" iyy="{yy}" iyz="{yz}" izz="{zz}"/></inertial></link>"#
    )
}

fn joint(name: &str, kind: &str, parent: &str, child: &str) -> String {
    format!(
        r#"<joint name="{name}" type="{kind}"><origin xyz="0 0 0.2"/><parent link="{parent}"/>
        <child link="{child}"/><axis xyz="0 1 0"/><limit lower="-1" upper="1" effort="10" velocity="2"/></joint>"#
    )
}

const BOX: [f64; 6] = [0.02, 0.0, 0.0, 0.03, 0.0, 0.04];

fn robot(parts: &[String]) -> String {
    format!(
        r#"<robot name="t"><link name="base"/>{}</robot>"#,
        parts.concat()
    )
}

/// base -j1- a -j2- b, with `b` given.
fn two_link(b: String) -> String {
    robot(&[
        link("a", 1.0, BOX),
        b,
        joint("j1", "revolute", "base", "a"),
        joint("j2", "revolute", "a", "b"),
    ])
}

fn build(urdf: &str) -> Result<dynamics::Model, ModelError> {
    from_urdf_str(urdf, &ChainSpec::default())
}

#[test]
fn a_two_link_chain_builds_with_its_limits() {
    let m = build(&two_link(link("b", 2.0, BOX))).unwrap();
    assert_eq!(m.nv(), 2);
    assert_eq!(m.joint_names().collect::<Vec<_>>(), ["j1", "j2"]);
    assert_eq!(m.joints()[0].limits.lower, -1.0);
    assert_eq!(m.joints()[0].limits.effort, 10.0);
    assert_eq!(m.tip_link(), "b");
}

#[test]
fn branching_tree_is_refused_naming_both_joints() {
    let urdf = robot(&[
        link("a", 1.0, BOX),
        link("b", 1.0, BOX),
        link("c", 1.0, BOX),
        joint("j1", "revolute", "base", "a"),
        joint("left", "prismatic", "a", "b"),
        joint("right", "revolute", "a", "c"),
    ]);
    let e = build(&urdf).unwrap_err();
    assert_eq!(
        e,
        ModelError::Branching {
            link: "a".into(),
            first: "left".into(),
            second: "right".into()
        }
    );
    assert!(
        e.to_string().contains("'left'") && e.to_string().contains("'right'"),
        "{e}"
    );
    // with the tip on one branch, the other is still a moving branch: refused
    let spec = ChainSpec {
        base: None,
        tip: Some("b".into()),
    };
    let e = from_urdf_str(&urdf, &spec).unwrap_err();
    assert!(
        matches!(e, ModelError::Branching { ref second, .. } if second == "right"),
        "{e}"
    );
}

#[test]
fn fixed_side_branches_are_merged_not_refused() {
    let urdf = robot(&[
        link("a", 1.0, BOX),
        link("sensor", 0.5, BOX),
        link("b", 1.0, BOX),
        joint("j1", "revolute", "base", "a"),
        joint("mount", "fixed", "a", "sensor"),
        joint("j2", "revolute", "a", "b"),
    ]);
    let m = build(&urdf).unwrap();
    assert_eq!(m.nv(), 2);
    assert_eq!(m.body_inertia(0).m, 1.5);
}

#[test]
fn continuous_joint_is_a_revolute_without_position_limits() {
    let urdf = two_link(link("b", 2.0, BOX)).replacen(
        r#"type="revolute"><origin xyz="0 0 0.2"/><parent link="a"/>"#,
        r#"type="continuous"><origin xyz="0 0 0.2"/><parent link="a"/>"#,
        1,
    );
    assert!(urdf.contains("continuous"));
    let m = build(&urdf).unwrap();
    assert_eq!(m.joints()[1].kind, JointKind::Revolute);
    assert_eq!(m.joints()[1].limits.lower, f64::NEG_INFINITY);
    assert_eq!(m.joints()[1].limits.upper, f64::INFINITY);
    assert_eq!(m.joints()[1].limits.effort, 10.0);
}

#[test]
fn unsupported_joint_type_is_refused_naming_the_joint() {
    for kind in ["floating", "planar"] {
        let urdf = two_link(link("b", 2.0, BOX)).replacen(
            r#"name="j2" type="revolute""#,
            &format!(r#"name="j2" type="{kind}""#),
            1,
        );
        let e = build(&urdf).unwrap_err();
        assert_eq!(
            e,
            ModelError::UnsupportedJoint {
                joint: "j2".into(),
                kind: kind.into()
            }
        );
    }
}

#[test]
fn negative_mass_is_refused_naming_the_link() {
    let e = build(&two_link(link("b", -2.0, BOX))).unwrap_err();
    assert_eq!(
        e,
        ModelError::Inertia {
            link: "b".into(),
            error: InertiaError::NegativeMass(-2.0)
        }
    );
    assert!(e.to_string().contains("link 'b'"), "{e}");
}

#[test]
fn inertia_not_positive_definite_is_refused_naming_the_link() {
    // a negative principal moment
    let e = build(&two_link(link(
        "b",
        2.0,
        [0.02, 0.0, 0.0, -0.01, 0.0, 0.02],
    )))
    .unwrap_err();
    assert!(
        matches!(e, ModelError::Inertia { ref link, error: InertiaError::NotPositiveDefinite(_) } if link == "b"),
        "{e}"
    );
    // a zero moment in a non-zero tensor (a rod): not a point mass, refused
    let e = build(&two_link(link("b", 2.0, [0.0, 0.0, 0.0, 0.01, 0.0, 0.01]))).unwrap_err();
    assert!(
        matches!(
            e,
            ModelError::Inertia {
                error: InertiaError::NotPositiveDefinite(_),
                ..
            }
        ),
        "{e}"
    );
    // off-diagonal terms that make it indefinite though the diagonal is positive
    let e = build(&two_link(link(
        "b",
        2.0,
        [0.01, 0.02, 0.0, 0.01, 0.0, 0.01],
    )))
    .unwrap_err();
    assert!(
        matches!(
            e,
            ModelError::Inertia {
                error: InertiaError::NotPositiveDefinite(_),
                ..
            }
        ),
        "{e}"
    );
}

#[test]
fn triangle_inequality_violation_is_refused_naming_the_link() {
    let e = build(&two_link(link("b", 2.0, [0.01, 0.0, 0.0, 0.01, 0.0, 0.03]))).unwrap_err();
    assert!(
        matches!(e, ModelError::Inertia { ref link, error: InertiaError::TriangleInequality(_) } if link == "b"),
        "{e}"
    );
    // exactly on the bound (a thin disc): accepted
    build(&two_link(link("b", 2.0, [0.01, 0.0, 0.0, 0.01, 0.0, 0.02]))).unwrap();
}

#[test]
fn point_mass_is_accepted_and_massless_inertia_refused() {
    build(&two_link(link("b", 2.0, [0.0; 6]))).unwrap();
    let e = build(&two_link(link("b", 0.0, BOX))).unwrap_err();
    assert!(
        matches!(
            e,
            ModelError::Inertia {
                error: InertiaError::MasslessWithInertia,
                ..
            }
        ),
        "{e}"
    );
}

#[test]
fn missing_tip_or_base_link_is_refused_naming_it() {
    let urdf = two_link(link("b", 2.0, BOX));
    let spec = ChainSpec {
        base: None,
        tip: Some("hand".into()),
    };
    assert_eq!(
        from_urdf_str(&urdf, &spec).unwrap_err(),
        ModelError::UnknownLink {
            role: "tip",
            name: "hand".into()
        }
    );
    let spec = ChainSpec {
        base: Some("pedestal".into()),
        tip: None,
    };
    assert!(matches!(
        from_urdf_str(&urdf, &spec),
        Err(ModelError::UnknownLink { role: "base", .. })
    ));
    // a tip that is not below the base
    let spec = ChainSpec {
        base: Some("b".into()),
        tip: Some("a".into()),
    };
    assert!(matches!(
        from_urdf_str(&urdf, &spec),
        Err(ModelError::TipNotBelowBase { .. })
    ));
}

#[test]
fn a_moving_joint_beyond_the_tip_is_refused() {
    let spec = ChainSpec {
        base: None,
        tip: Some("a".into()),
    };
    let e = from_urdf_str(&two_link(link("b", 2.0, BOX)), &spec).unwrap_err();
    assert_eq!(
        e,
        ModelError::MovingBeyondTip {
            joint: "j2".into(),
            tip: "a".into()
        }
    );
}

#[test]
fn mimic_zero_axis_and_too_many_joints_are_refused() {
    let urdf = two_link(link("b", 2.0, BOX)).replacen(
        r#"<child link="b"/>"#,
        r#"<child link="b"/><mimic joint="j1"/>"#,
        1,
    );
    assert_eq!(build(&urdf).unwrap_err(), ModelError::Mimic("j2".into()));
    let urdf = two_link(link("b", 2.0, BOX)).replacen(
        r#"<axis xyz="0 1 0"/>"#,
        r#"<axis xyz="0 0 0"/>"#,
        1,
    );
    assert!(
        matches!(build(&urdf).unwrap_err(), ModelError::BadAxis { ref joint, .. } if joint == "j1")
    );
    let n = dynamics::MAX_JOINTS + 1;
    let mut parts = Vec::new();
    for i in 0..n {
        parts.push(link(&format!("l{i}"), 1.0, BOX));
        let parent = if i == 0 {
            "base".to_string()
        } else {
            format!("l{}", i - 1)
        };
        parts.push(joint(
            &format!("j{i}"),
            "revolute",
            &parent,
            &format!("l{i}"),
        ));
    }
    assert_eq!(
        build(&robot(&parts)).unwrap_err(),
        ModelError::TooManyJoints(n)
    );
}

#[test]
fn original_panda_with_moving_fingers_is_refused_as_a_tree() {
    // the shipped file with the fingers made prismatic again, as upstream has them
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../robots/panda.urdf");
    let text = std::fs::read_to_string(path).unwrap();
    let upstream = text.replace(
        r#"<joint name="panda_finger_joint1" type="fixed">"#,
        r#"<joint name="panda_finger_joint1" type="prismatic"><axis xyz="0 1 0"/><limit effort="100" lower="0.0" upper="0.04" velocity="0.2"/>"#,
    ).replace(
        r#"<joint name="panda_finger_joint2" type="fixed">"#,
        r#"<joint name="panda_finger_joint2" type="prismatic"><axis xyz="0 -1 0"/><limit effort="100" lower="0.0" upper="0.04" velocity="0.2"/>"#,
    );
    let e = build(&upstream).unwrap_err();
    assert_eq!(
        e,
        ModelError::Branching {
            link: "panda_hand".into(),
            first: "panda_finger_joint1".into(),
            second: "panda_finger_joint2".into()
        }
    );
}
