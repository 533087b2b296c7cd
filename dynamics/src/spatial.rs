//! Fixed-size spatial algebra (Featherstone 2008, ch. 2), written out on 3-vectors
//! so that nothing is a 6×6 product where the structure allows less.
//!
//! Conventions:
//! - A motion (twist) is `(w, v)`: angular velocity, then the linear velocity of
//!   the point at the frame's origin. A force (wrench) is `(n, f)`: moment about
//!   the origin, then force. (Featherstone orders them angular first; Pinocchio
//!   linear first. Only the storage differs: every formula is the same.)
//! - A placement [`Se3`] `(r, p)` of frame B in frame A maps B-coordinates to
//!   A-coordinates: `x_A = r x_B + p`.
//! - An [`Inertia`] is stored as its ten standard parameters about the frame's
//!   origin, `(m, h = m c, I_o)`, in which a sum of bodies is a plain sum and
//!   the regressor is linear (Atkeson, An & Hollerbach 1986).

use nalgebra::{Matrix3, Vector3};

/// `[x]×`, the matrix of `x × ·`.
#[inline(always)]
pub fn skew(x: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -x.z, x.y, x.z, 0.0, -x.x, -x.y, x.x, 0.0)
}

/// A spatial motion vector (twist or spatial acceleration).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Motion {
    /// Angular part.
    pub w: Vector3<f64>,
    /// Linear part (at the frame's origin).
    pub v: Vector3<f64>,
}

/// A spatial force vector (wrench), moment about the frame's origin first.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Force {
    /// Moment about the origin.
    pub n: Vector3<f64>,
    /// Force.
    pub f: Vector3<f64>,
}

impl Motion {
    pub const ZERO: Motion = Motion {
        w: Vector3::new(0.0, 0.0, 0.0),
        v: Vector3::new(0.0, 0.0, 0.0),
    };

    #[inline(always)]
    pub fn new(w: Vector3<f64>, v: Vector3<f64>) -> Self {
        Self { w, v }
    }

    #[inline(always)]
    pub fn scale(&self, s: f64) -> Motion {
        Motion::new(self.w * s, self.v * s)
    }

    #[inline(always)]
    pub fn add(&self, o: &Motion) -> Motion {
        Motion::new(self.w + o.w, self.v + o.v)
    }

    /// `self × m` (the motion cross product, Featherstone eq 2.31).
    #[inline(always)]
    pub fn cross(&self, m: &Motion) -> Motion {
        Motion::new(self.w.cross(&m.w), self.w.cross(&m.v) + self.v.cross(&m.w))
    }

    /// `self ×* f` (the force cross product, Featherstone eq 2.32).
    #[inline(always)]
    pub fn cross_force(&self, f: &Force) -> Force {
        Force {
            n: self.w.cross(&f.n) + self.v.cross(&f.f),
            f: self.w.cross(&f.f),
        }
    }

    /// The scalar product with a force (power).
    #[inline(always)]
    pub fn dot(&self, f: &Force) -> f64 {
        self.w.dot(&f.n) + self.v.dot(&f.f)
    }
}

impl Force {
    pub const ZERO: Force = Force {
        n: Vector3::new(0.0, 0.0, 0.0),
        f: Vector3::new(0.0, 0.0, 0.0),
    };

    #[inline(always)]
    pub fn add(&self, o: &Force) -> Force {
        Force {
            n: self.n + o.n,
            f: self.f + o.f,
        }
    }

    #[inline(always)]
    pub fn scale(&self, s: f64) -> Force {
        Force {
            n: self.n * s,
            f: self.f * s,
        }
    }
}

/// A rigid placement: frame B in frame A, `x_A = r x_B + p`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Se3 {
    pub r: Matrix3<f64>,
    pub p: Vector3<f64>,
}

impl Default for Se3 {
    fn default() -> Self {
        Self::IDENTITY
    }
}

impl Se3 {
    pub const IDENTITY: Se3 = Se3 {
        r: Matrix3::new(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0),
        p: Vector3::new(0.0, 0.0, 0.0),
    };

    /// URDF `<origin xyz rpy>`: `r = Rz(yaw) Ry(pitch) Rx(roll)`.
    pub fn from_xyz_rpy(xyz: [f64; 3], rpy: [f64; 3]) -> Se3 {
        let (sr, cr) = rpy[0].sin_cos();
        let (sp, cp) = rpy[1].sin_cos();
        let (sy, cy) = rpy[2].sin_cos();
        let rx = Matrix3::new(1.0, 0.0, 0.0, 0.0, cr, -sr, 0.0, sr, cr);
        let ry = Matrix3::new(cp, 0.0, sp, 0.0, 1.0, 0.0, -sp, 0.0, cp);
        let rz = Matrix3::new(cy, -sy, 0.0, sy, cy, 0.0, 0.0, 0.0, 1.0);
        Se3 {
            r: rz * ry * rx,
            p: Vector3::from(xyz),
        }
    }

    /// `self * other`: placement of C in A from B in A (self) and C in B.
    #[inline(always)]
    pub fn compose(&self, o: &Se3) -> Se3 {
        Se3 {
            r: self.r * o.r,
            p: self.r * o.p + self.p,
        }
    }

    /// A point of B in A coordinates.
    #[inline(always)]
    pub fn point(&self, x: &Vector3<f64>) -> Vector3<f64> {
        self.r * x + self.p
    }

    /// A motion given in B, expressed in A.
    #[inline(always)]
    pub fn act_motion(&self, m: &Motion) -> Motion {
        let w = self.r * m.w;
        Motion::new(w, self.r * m.v + self.p.cross(&w))
    }

    /// A motion given in A, expressed in B (Featherstone's `X` from A to B).
    #[inline(always)]
    pub fn act_inv_motion(&self, m: &Motion) -> Motion {
        let rt = self.r.transpose();
        Motion::new(rt * m.w, rt * (m.v - self.p.cross(&m.w)))
    }

    /// A force given in B, expressed in A (Featherstone's `X*` from B to A).
    #[inline(always)]
    pub fn act_force(&self, f: &Force) -> Force {
        let ff = self.r * f.f;
        Force {
            n: self.r * f.n + self.p.cross(&ff),
            f: ff,
        }
    }

    /// An inertia given about B's origin in B, expressed about A's origin in A.
    #[inline(always)]
    pub fn act_inertia(&self, i: &Inertia) -> Inertia {
        let h = self.r * i.h;
        let p = self.p;
        let rot = self.r * i.i_o * self.r.transpose();
        // I_A = R I_B Rᵀ − ([h]×[p]× + [p]×[h]×) − m [p]×², with
        // [a]×[b]× = b aᵀ − (a·b) 1.
        let hp = h.dot(&p);
        let pp = p.dot(&p);
        let i_o = rot - (p * h.transpose() + h * p.transpose()) - i.m * (p * p.transpose())
            + Matrix3::from_diagonal_element(2.0 * hp + i.m * pp);
        Inertia {
            m: i.m,
            h: h + i.m * p,
            i_o,
        }
    }
}

/// A rigid body's inertia about a frame's origin: the ten standard parameters
/// `m`, `h = m c` and `I_o = I_c − m [c]×²` (Pinocchio's
/// `Inertia::toDynamicParameters`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Inertia {
    pub m: f64,
    pub h: Vector3<f64>,
    /// Rotational inertia about the frame's origin (symmetric).
    pub i_o: Matrix3<f64>,
}

impl Default for Inertia {
    fn default() -> Self {
        Self::ZERO
    }
}

impl Inertia {
    pub const ZERO: Inertia = Inertia {
        m: 0.0,
        h: Vector3::new(0.0, 0.0, 0.0),
        i_o: Matrix3::new(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
    };

    /// From mass, centre of mass and rotational inertia about the centre of mass,
    /// all in this frame.
    pub fn from_com(m: f64, c: Vector3<f64>, i_c: Matrix3<f64>) -> Inertia {
        let sc = skew(&c);
        Inertia {
            m,
            h: m * c,
            i_o: i_c - m * sc * sc,
        }
    }

    /// The ten parameters in Pinocchio's order
    /// `[m, mc_x, mc_y, mc_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz]`.
    pub fn to_dynamic_parameters(&self) -> [f64; 10] {
        let i = &self.i_o;
        [
            self.m,
            self.h.x,
            self.h.y,
            self.h.z,
            i[(0, 0)],
            i[(0, 1)],
            i[(1, 1)],
            i[(0, 2)],
            i[(1, 2)],
            i[(2, 2)],
        ]
    }

    /// The inverse of [`Self::to_dynamic_parameters`].
    pub fn from_dynamic_parameters(p: &[f64; 10]) -> Inertia {
        Inertia {
            m: p[0],
            h: Vector3::new(p[1], p[2], p[3]),
            i_o: Matrix3::new(p[4], p[5], p[7], p[5], p[6], p[8], p[7], p[8], p[9]),
        }
    }

    #[inline(always)]
    pub fn add(&self, o: &Inertia) -> Inertia {
        Inertia {
            m: self.m + o.m,
            h: self.h + o.h,
            i_o: self.i_o + o.i_o,
        }
    }

    /// The momentum `I v` of a body moving with twist `v`.
    #[inline(always)]
    pub fn mul_motion(&self, v: &Motion) -> Force {
        Force {
            n: self.i_o * v.w + self.h.cross(&v.v),
            f: self.m * v.v - self.h.cross(&v.w),
        }
    }

    /// `½ vᵀ I v`.
    #[inline(always)]
    pub fn kinetic_energy(&self, v: &Motion) -> f64 {
        0.5 * v.dot(&self.mul_motion(v))
    }
}

/// A general symmetric 6×6 spatial (articulated-body) inertia in 3×3 blocks,
/// `[[a, b], [bᵀ, c]]` acting on `(w, v)`: `(a w + b v, bᵀ w + c v)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Articulated {
    pub a: Matrix3<f64>,
    pub b: Matrix3<f64>,
    pub c: Matrix3<f64>,
}

impl Default for Articulated {
    fn default() -> Self {
        Self {
            a: Matrix3::zeros(),
            b: Matrix3::zeros(),
            c: Matrix3::zeros(),
        }
    }
}

impl Articulated {
    /// The 6×6 form of a rigid-body inertia: `a = I_o`, `b = [h]×`, `c = m 1`.
    #[inline(always)]
    pub fn from_inertia(i: &Inertia) -> Self {
        Self {
            a: i.i_o,
            b: skew(&i.h),
            c: Matrix3::from_diagonal_element(i.m),
        }
    }

    #[inline(always)]
    pub fn mul_motion(&self, m: &Motion) -> Force {
        Force {
            n: self.a * m.w + self.b * m.v,
            f: self.b.tr_mul(&m.w) + self.c * m.v,
        }
    }

    /// `self − u uᵀ / d` for a force-like column `u` (ABA's articulated update).
    #[inline(always)]
    pub fn sub_outer(&self, u: &Force, d_inv: f64) -> Articulated {
        let un = u.n * d_inv;
        let uf = u.f * d_inv;
        Articulated {
            a: self.a - un * u.n.transpose(),
            b: self.b - un * u.f.transpose(),
            c: self.c - uf * u.f.transpose(),
        }
    }

    /// Adds this inertia, given in B, to `acc`, given in A, where `x` is B in A:
    /// `acc += X* self X⁻¹` (Featherstone eq 2.66), written on 3×3 blocks.
    #[inline(always)]
    pub fn add_to_parent(&self, x: &Se3, acc: &mut Articulated) {
        let r = &x.r;
        let rt = r.transpose();
        let a = r * self.a * rt;
        let b = r * self.b * rt;
        let c = r * self.c * rt;
        let px = skew(&x.p);
        // [[1, P], [0, 1]] [[A, B], [Bᵀ, C]] [[1, 0], [−P, 1]]:
        // A − BP + PBᵀ − PCP, and PBᵀ = −(BP)ᵀ since P is skew
        let pc = px * c;
        let bp = b * px;
        acc.a += a - bp - bp.transpose() - pc * px;
        acc.b += b + pc;
        acc.c += c;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix6, Vector6};

    fn m6(m: &Motion) -> Vector6<f64> {
        Vector6::new(m.w.x, m.w.y, m.w.z, m.v.x, m.v.y, m.v.z)
    }
    fn f6(f: &Force) -> Vector6<f64> {
        Vector6::new(f.n.x, f.n.y, f.n.z, f.f.x, f.f.y, f.f.z)
    }
    /// Featherstone's 6×6 motion transform from A to B for `x` = B in A.
    fn x_motion(x: &Se3) -> Matrix6<f64> {
        let rt = x.r.transpose();
        let mut m = Matrix6::zeros();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&rt);
        m.fixed_view_mut::<3, 3>(3, 3).copy_from(&rt);
        m.fixed_view_mut::<3, 3>(3, 0)
            .copy_from(&(-rt * skew(&x.p)));
        m
    }
    fn i6(i: &Articulated) -> Matrix6<f64> {
        let mut m = Matrix6::zeros();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(&i.a);
        m.fixed_view_mut::<3, 3>(0, 3).copy_from(&i.b);
        m.fixed_view_mut::<3, 3>(3, 0).copy_from(&i.b.transpose());
        m.fixed_view_mut::<3, 3>(3, 3).copy_from(&i.c);
        m
    }
    fn placement() -> Se3 {
        Se3::from_xyz_rpy([0.3, -0.2, 0.7], [0.4, -1.1, 2.3])
    }
    fn body() -> Inertia {
        Inertia::from_com(
            2.0,
            Vector3::new(0.1, -0.3, 0.2),
            Matrix3::new(0.5, 0.01, -0.02, 0.01, 0.4, 0.03, -0.02, 0.03, 0.3),
        )
    }

    #[test]
    fn placement_actions_agree_with_featherstone_6x6_matrices() {
        let x = placement();
        let xm = x_motion(&x);
        let m = Motion::new(Vector3::new(1.0, 2.0, -0.5), Vector3::new(-0.3, 0.8, 1.5));
        assert!((m6(&x.act_inv_motion(&m)) - xm * m6(&m)).norm() < 1e-12);
        assert!((m6(&x.act_motion(&x.act_inv_motion(&m))) - m6(&m)).norm() < 1e-12);
        let f = Force {
            n: Vector3::new(0.2, -1.0, 0.4),
            f: Vector3::new(3.0, 0.1, -2.0),
        };
        // X* = X⁻ᵀ
        let xf = xm.transpose();
        assert!((f6(&x.act_force(&f)) - xf * f6(&f)).norm() < 1e-12);
        // rigid inertia and its articulated form transform alike
        let i = body();
        let ia = Articulated::from_inertia(&i);
        let want = xf * i6(&ia) * xm;
        let mut acc = Articulated::default();
        ia.add_to_parent(&x, &mut acc);
        assert!((i6(&acc) - want).norm() < 1e-12);
        let moved = Articulated::from_inertia(&x.act_inertia(&i));
        assert!((i6(&moved) - want).norm() < 1e-12);
        assert!((f6(&i.mul_motion(&m)) - i6(&ia) * m6(&m)).norm() < 1e-12);
    }

    #[test]
    fn dynamic_parameters_round_trip_in_pinocchio_order() {
        let i = body();
        let p = i.to_dynamic_parameters();
        assert_eq!(p[0], 2.0);
        assert!((p[1] - 0.2).abs() < 1e-15 && (p[2] + 0.6).abs() < 1e-15);
        assert_eq!(Inertia::from_dynamic_parameters(&p), i);
    }
}
