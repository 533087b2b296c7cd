//! A [`Model`] from URDF (urdf-rs): the serial chain from a base link to a tip
//! link, fixed joints merged into their parent body, everything else refused
//! with the name of the joint or link at fault.

use std::collections::HashMap;
use std::path::Path;

use nalgebra::{Matrix3, Vector3};

use crate::model::{check_inertia, InertiaError, Joint, JointKind, JointLimits, Model};
use crate::spatial::{Inertia, Se3};
use crate::MAX_JOINTS;

/// Where the chain starts and ends. `None` takes the URDF's root link, and the
/// last moving joint's child link.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ChainSpec {
    pub base: Option<String>,
    pub tip: Option<String>,
}

/// Why a URDF gave no model.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModelError {
    #[error("cannot read {path}: {reason}")]
    Read { path: String, reason: String },
    #[error("not a URDF urdf-rs can parse: {0}")]
    Parse(String),
    #[error("{role} link '{name}' is not in the URDF")]
    UnknownLink { role: &'static str, name: String },
    #[error("link '{0}' is the child of two joints ('{1}', '{2}'): not a tree")]
    TwoParents(String, String, String),
    #[error("the URDF has {0} root links ({1}): name the base link")]
    ManyRoots(usize, String),
    #[error("tip link '{tip}' is not below base link '{base}'")]
    TipNotBelowBase { base: String, tip: String },
    #[error(
        "not a serial chain: link '{link}' carries two moving branches, through joints \
         '{first}' and '{second}' (lock one by making it fixed, or pick a base/tip on one branch)"
    )]
    Branching {
        link: String,
        first: String,
        second: String,
    },
    #[error(
        "joint '{joint}' moves links beyond the tip '{tip}': make it fixed, or choose a tip beyond it"
    )]
    MovingBeyondTip { joint: String, tip: String },
    #[error("joint '{joint}' is of type {kind}: only revolute, continuous, prismatic and fixed are supported")]
    UnsupportedJoint { joint: String, kind: String },
    #[error("joint '{0}' mimics another joint: mimic joints are not supported (make it fixed)")]
    Mimic(String),
    #[error("joint '{joint}': axis {axis:?} is zero or not finite")]
    BadAxis { joint: String, axis: [f64; 3] },
    #[error("joint '{joint}': origin {what} {value:?} is not finite")]
    BadOrigin {
        joint: String,
        what: &'static str,
        value: [f64; 3],
    },
    #[error("joint '{joint}': limit {what} = {value} is not valid ({why})")]
    BadLimit {
        joint: String,
        what: &'static str,
        value: f64,
        why: &'static str,
    },
    #[error("joint '{joint}': <dynamics {what}=\"{value}\"> must be finite and >= 0")]
    BadFriction {
        joint: String,
        what: &'static str,
        value: f64,
    },
    #[error("link '{link}': non-physical inertial: {error}")]
    Inertia { link: String, error: InertiaError },
    #[error("link '{link}': inertial origin is not finite")]
    BadInertialOrigin { link: String },
    #[error("no moving joint between base '{base}' and tip '{tip}'")]
    NoJoints { base: String, tip: String },
    #[error("{0} moving joints: more than MAX_JOINTS = {max}", max = MAX_JOINTS)]
    TooManyJoints(usize),
}

/// Reads a URDF file (see [`from_urdf_str`]).
pub fn from_urdf_file(path: impl AsRef<Path>, spec: &ChainSpec) -> Result<Model, ModelError> {
    let path = path.as_ref();
    let text = std::fs::read_to_string(path).map_err(|e| ModelError::Read {
        path: path.display().to_string(),
        reason: e.to_string(),
    })?;
    from_urdf_str(&text, spec)
}

/// Builds the chain model of a URDF document. Armature is zero and the payload
/// none; set them on the model.
pub fn from_urdf_str(text: &str, spec: &ChainSpec) -> Result<Model, ModelError> {
    let robot = urdf_rs::read_from_string(text).map_err(|e| ModelError::Parse(e.to_string()))?;
    let tree = Tree::new(&robot)?;
    tree.build(spec)
}

/// The URDF as a tree: for each link, its parent joint and its child joints.
struct Tree<'a> {
    robot: &'a urdf_rs::Robot,
    link: HashMap<&'a str, usize>,
    parent: HashMap<&'a str, usize>,
    children: HashMap<&'a str, Vec<usize>>,
}

fn moving(j: &urdf_rs::Joint) -> bool {
    !matches!(j.joint_type, urdf_rs::JointType::Fixed)
}

impl<'a> Tree<'a> {
    fn new(robot: &'a urdf_rs::Robot) -> Result<Self, ModelError> {
        let link = robot
            .links
            .iter()
            .enumerate()
            .map(|(i, l)| (l.name.as_str(), i))
            .collect::<HashMap<_, _>>();
        let mut parent: HashMap<&str, usize> = HashMap::new();
        let mut children: HashMap<&str, Vec<usize>> = HashMap::new();
        for (k, j) in robot.joints.iter().enumerate() {
            for (role, name) in [("parent", &j.parent.link), ("child", &j.child.link)] {
                if !link.contains_key(name.as_str()) {
                    return Err(ModelError::UnknownLink {
                        role: if role == "parent" {
                            "a joint's parent"
                        } else {
                            "a joint's child"
                        },
                        name: name.clone(),
                    });
                }
            }
            if let Some(&other) = parent.get(j.child.link.as_str()) {
                return Err(ModelError::TwoParents(
                    j.child.link.clone(),
                    robot.joints[other].name.clone(),
                    j.name.clone(),
                ));
            }
            parent.insert(j.child.link.as_str(), k);
            children.entry(j.parent.link.as_str()).or_default().push(k);
        }
        Ok(Self {
            robot,
            link,
            parent,
            children,
        })
    }

    fn joint(&self, k: usize) -> &'a urdf_rs::Joint {
        &self.robot.joints[k]
    }

    fn kids(&self, link: &str) -> &[usize] {
        self.children.get(link).map(|v| v.as_slice()).unwrap_or(&[])
    }

    /// The first moving joint in the subtree hanging from joint `k` (itself included).
    fn moving_in(&self, k: usize) -> Option<usize> {
        let j = self.joint(k);
        if moving(j) {
            return Some(k);
        }
        self.kids(&j.child.link)
            .iter()
            .find_map(|&c| self.moving_in(c))
    }

    fn root(&self) -> Result<String, ModelError> {
        let roots: Vec<&str> = self
            .robot
            .links
            .iter()
            .map(|l| l.name.as_str())
            .filter(|n| !self.parent.contains_key(n))
            .collect();
        match roots.as_slice() {
            [one] => Ok(one.to_string()),
            _ => Err(ModelError::ManyRoots(roots.len(), roots.join(", "))),
        }
    }

    fn check_link(&self, role: &'static str, name: &str) -> Result<(), ModelError> {
        if self.link.contains_key(name) {
            Ok(())
        } else {
            Err(ModelError::UnknownLink {
                role,
                name: name.to_string(),
            })
        }
    }

    /// The joints from `base` down to `tip` (tip given), or down the only
    /// moving branch (tip not given; the tip is then the last moving joint's child).
    fn path(&self, base: &str, tip: Option<&str>) -> Result<(Vec<usize>, String), ModelError> {
        if let Some(tip) = tip {
            let mut path = Vec::new();
            let mut at = tip;
            while at != base {
                let Some(&k) = self.parent.get(at) else {
                    return Err(ModelError::TipNotBelowBase {
                        base: base.to_string(),
                        tip: tip.to_string(),
                    });
                };
                path.push(k);
                at = self.joint(k).parent.link.as_str();
            }
            path.reverse();
            return Ok((path, tip.to_string()));
        }
        let mut path = Vec::new();
        let mut at = base.to_string();
        let mut tip = base.to_string();
        loop {
            let mut branches = self
                .kids(&at)
                .iter()
                .filter_map(|&c| self.moving_in(c).map(|m| (c, m)));
            let Some((next, first)) = branches.next() else {
                break;
            };
            if let Some((_, second)) = branches.next() {
                return Err(ModelError::Branching {
                    link: at,
                    first: self.joint(first).name.clone(),
                    second: self.joint(second).name.clone(),
                });
            }
            path.push(next);
            at = self.joint(next).child.link.clone();
            if moving(self.joint(next)) {
                tip = at.clone();
            }
        }
        // trailing fixed joints after the last moving one are merged, not walked
        while let Some(&k) = path.last() {
            if moving(self.joint(k)) {
                break;
            }
            path.pop();
        }
        Ok((path, tip))
    }

    fn build(&self, spec: &ChainSpec) -> Result<Model, ModelError> {
        let base = match &spec.base {
            Some(b) => {
                self.check_link("base", b)?;
                b.clone()
            }
            None => self.root()?,
        };
        if let Some(t) = &spec.tip {
            self.check_link("tip", t)?;
        }
        let (path, tip) = self.path(&base, spec.tip.as_deref())?;
        for &k in &path {
            check_joint(self.joint(k))?;
        }
        let on_path: Vec<&str> = path
            .iter()
            .map(|&k| self.joint(k).child.link.as_str())
            .collect();
        let n = path.iter().filter(|&&k| moving(self.joint(k))).count();
        if n == 0 {
            return Err(ModelError::NoJoints { base, tip });
        }
        if n > MAX_JOINTS {
            return Err(ModelError::TooManyJoints(n));
        }

        // Walk the path: each moving joint starts a body; fixed joints on the
        // path fold into the next joint's placement; every off-path subtree
        // must be fixed-only and is merged into the body it hangs from.
        let mut joints = Vec::with_capacity(n);
        let mut bodies: Vec<Inertia> = Vec::with_capacity(n);
        let (mut viscous, mut coulomb) = (Vec::with_capacity(n), Vec::with_capacity(n));
        // the current link's frame in the current body's frame (the base before joint 0)
        let mut link_in_body = Se3::IDENTITY;
        let mut at = base.as_str();
        let mut tip_placement = Se3::IDENTITY;
        for (step, &k) in path.iter().enumerate() {
            let next_on_path = Some(k);
            self.merge_side_branches(
                at,
                next_on_path,
                &link_in_body,
                &mut bodies,
                joints.len(),
                &tip,
            )?;
            let j = self.joint(k);
            let origin = Se3::from_xyz_rpy(j.origin.xyz.0, j.origin.rpy.0);
            if moving(j) {
                joints.push(self.moving_joint(j, link_in_body.compose(&origin))?);
                let d = j.dynamics.clone().unwrap_or_default();
                viscous.push(d.damping);
                coulomb.push(d.friction);
                bodies.push(Inertia::ZERO);
                link_in_body = Se3::IDENTITY;
            } else {
                link_in_body = link_in_body.compose(&origin);
            }
            at = on_path[step];
            if !joints.is_empty() {
                let b = bodies.last_mut().expect("a body per joint");
                *b = b.add(&self.link_inertia(at, &link_in_body)?);
            }
            if at == tip {
                tip_placement = link_in_body;
            }
        }
        // below the tip: fixed links only, merged into the last body
        self.merge_side_branches(at, None, &link_in_body, &mut bodies, joints.len(), &tip)?;
        Ok(Model::assemble(
            self.robot.name.clone(),
            base,
            tip,
            tip_placement,
            joints,
            bodies,
            viscous,
            coulomb,
        ))
    }

    /// Merges the fixed subtrees hanging from `link` (other than the path's next
    /// joint) into the current body; a moving joint there is a branch.
    fn merge_side_branches(
        &self,
        link: &str,
        next_on_path: Option<usize>,
        link_in_body: &Se3,
        bodies: &mut [Inertia],
        n_bodies: usize,
        tip: &str,
    ) -> Result<(), ModelError> {
        for &c in self.kids(link) {
            if Some(c) == next_on_path {
                continue;
            }
            if let Some(m) = self.moving_in(c) {
                let m = self.joint(m).name.clone();
                return Err(match next_on_path {
                    Some(p) => ModelError::Branching {
                        link: link.to_string(),
                        first: self
                            .moving_in(p)
                            .map(|x| self.joint(x).name.clone())
                            .unwrap_or_else(|| self.joint(p).name.clone()),
                        second: m,
                    },
                    None => ModelError::MovingBeyondTip {
                        joint: m,
                        tip: tip.to_string(),
                    },
                });
            }
            let j = self.joint(c);
            let child_in_body =
                link_in_body.compose(&Se3::from_xyz_rpy(j.origin.xyz.0, j.origin.rpy.0));
            let inertia = self.link_inertia(&j.child.link, &child_in_body)?;
            if n_bodies > 0 {
                bodies[n_bodies - 1] = bodies[n_bodies - 1].add(&inertia);
            }
            self.merge_side_branches(&j.child.link, None, &child_in_body, bodies, n_bodies, tip)?;
        }
        Ok(())
    }

    /// A link's `<inertial>`, checked, expressed in the body frame.
    fn link_inertia(&self, name: &str, link_in_body: &Se3) -> Result<Inertia, ModelError> {
        let l = &self.robot.links[self.link[name]];
        let inl = &l.inertial;
        let t = &inl.inertia;
        let i_c = Matrix3::new(
            t.ixx, t.ixy, t.ixz, t.ixy, t.iyy, t.iyz, t.ixz, t.iyz, t.izz,
        );
        check_inertia(inl.mass.value, &i_c).map_err(|error| ModelError::Inertia {
            link: name.to_string(),
            error,
        })?;
        let (xyz, rpy) = (inl.origin.xyz.0, inl.origin.rpy.0);
        if xyz.iter().chain(rpy.iter()).any(|x| !x.is_finite()) {
            return Err(ModelError::BadInertialOrigin {
                link: name.to_string(),
            });
        }
        let frame = Se3::from_xyz_rpy(xyz, rpy);
        // about the centre of mass in the inertial frame, then in the link frame
        let at_com = Inertia::from_com(inl.mass.value, Vector3::zeros(), i_c);
        Ok(link_in_body.compose(&frame).act_inertia(&at_com))
    }

    fn moving_joint(&self, j: &urdf_rs::Joint, placement: Se3) -> Result<Joint, ModelError> {
        let a = Vector3::from(j.axis.xyz.0);
        let norm = a.norm();
        if !(norm.is_finite() && norm > 0.0) {
            return Err(ModelError::BadAxis {
                joint: j.name.clone(),
                axis: j.axis.xyz.0,
            });
        }
        let (kind, limits) = match j.joint_type {
            urdf_rs::JointType::Continuous => (
                JointKind::Revolute,
                JointLimits {
                    lower: f64::NEG_INFINITY,
                    upper: f64::INFINITY,
                    velocity: positive_or_inf(j.limit.velocity),
                    effort: positive_or_inf(j.limit.effort),
                },
            ),
            urdf_rs::JointType::Revolute => (JointKind::Revolute, limits(j)?),
            _ => (JointKind::Prismatic, limits(j)?),
        };
        Ok(Joint {
            name: j.name.clone(),
            link: j.child.link.clone(),
            kind,
            axis: a / norm,
            placement,
            limits,
        })
    }
}

/// A URDF `<limit>` of 0 effort or velocity means "not given" in practice.
fn positive_or_inf(x: f64) -> f64 {
    if x > 0.0 {
        x
    } else {
        f64::INFINITY
    }
}

fn limits(j: &urdf_rs::Joint) -> Result<JointLimits, ModelError> {
    let l = &j.limit;
    let bad = |what, value, why| ModelError::BadLimit {
        joint: j.name.clone(),
        what,
        value,
        why,
    };
    if l.lower.is_nan() {
        return Err(bad("lower", l.lower, "not a number"));
    }
    if l.upper.is_nan() || l.upper < l.lower {
        return Err(bad("upper", l.upper, "below lower"));
    }
    if l.velocity.is_nan() || l.velocity < 0.0 {
        return Err(bad("velocity", l.velocity, "negative"));
    }
    if l.effort.is_nan() || l.effort < 0.0 {
        return Err(bad("effort", l.effort, "negative"));
    }
    Ok(JointLimits {
        lower: l.lower,
        upper: l.upper,
        velocity: positive_or_inf(l.velocity),
        effort: positive_or_inf(l.effort),
    })
}

/// Joint type, mimic, origin and friction checks for a joint on the chain.
fn check_joint(j: &urdf_rs::Joint) -> Result<(), ModelError> {
    use urdf_rs::JointType as T;
    let kind = match j.joint_type {
        T::Revolute | T::Continuous | T::Prismatic | T::Fixed => None,
        T::Floating => Some("floating"),
        T::Planar => Some("planar"),
        T::Spherical => Some("spherical"),
    };
    if let Some(kind) = kind {
        return Err(ModelError::UnsupportedJoint {
            joint: j.name.clone(),
            kind: kind.to_string(),
        });
    }
    if j.mimic.is_some() && moving(j) {
        return Err(ModelError::Mimic(j.name.clone()));
    }
    for (what, v) in [("xyz", j.origin.xyz.0), ("rpy", j.origin.rpy.0)] {
        if v.iter().any(|x| !x.is_finite()) {
            return Err(ModelError::BadOrigin {
                joint: j.name.clone(),
                what,
                value: v,
            });
        }
    }
    if let Some(d) = &j.dynamics {
        for (what, value) in [("damping", d.damping), ("friction", d.friction)] {
            if !(value.is_finite() && value >= 0.0) {
                return Err(ModelError::BadFriction {
                    joint: j.name.clone(),
                    what,
                    value,
                });
            }
        }
    }
    Ok(())
}
