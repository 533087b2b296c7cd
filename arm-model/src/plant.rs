use nalgebra::Vector2;

use crate::ArmModel;

/// Joint state of the simulated arm.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PlantState {
    pub q: Vector2<f64>,
    pub qd: Vector2<f64>,
    /// Acceleration at the end of the last integration step under the torque held
    /// over it: what an ideal accelerometer would have read just before t_k.
    pub qdd: Vector2<f64>,
}

/// One classical RK4 step of the arm under a constant torque `tau` (zero-order hold).
/// Returns `None` if the dynamics became non-finite.
#[inline]
pub fn rk4_step(
    model: &ArmModel,
    q: &Vector2<f64>,
    qd: &Vector2<f64>,
    tau: &Vector2<f64>,
    h: f64,
) -> Option<(Vector2<f64>, Vector2<f64>)> {
    let f = |q: &Vector2<f64>, qd: &Vector2<f64>| model.forward_dynamics(q, qd, tau);
    let k1v = f(q, qd)?;
    let k1q = *qd;
    let q2 = q + k1q * (0.5 * h);
    let v2 = qd + k1v * (0.5 * h);
    let k2v = f(&q2, &v2)?;
    let k2q = v2;
    let q3 = q + k2q * (0.5 * h);
    let v3 = qd + k2v * (0.5 * h);
    let k3v = f(&q3, &v3)?;
    let k3q = v3;
    let q4 = q + k3q * h;
    let v4 = qd + k3v * h;
    let k4v = f(&q4, &v4)?;
    let k4q = v4;
    let qn = q + (k1q + k2q * 2.0 + k3q * 2.0 + k4q) * (h / 6.0);
    let vn = qd + (k1v + k2v * 2.0 + k3v * 2.0 + k4v) * (h / 6.0);
    Some((qn, vn))
}

/// The simulated arm: true model, state, and the integration schedule.
#[derive(Debug, Clone)]
pub struct Plant {
    pub model: ArmModel,
    pub state: PlantState,
    /// Control period, s.
    pub dt: f64,
    /// RK4 substeps per control period.
    pub substeps: u32,
}

/// The integrator produced a non-finite state; the plant keeps its last good one.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct IntegrationError;

impl core::fmt::Display for IntegrationError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("integration produced a non-finite state")
    }
}
impl std::error::Error for IntegrationError {}

impl Plant {
    pub fn new(
        model: ArmModel,
        q0: Vector2<f64>,
        qd0: Vector2<f64>,
        dt: f64,
        substeps: u32,
    ) -> Self {
        let qdd = model
            .forward_dynamics(&q0, &qd0, &Vector2::zeros())
            .unwrap_or_default();
        Self {
            model,
            state: PlantState {
                q: q0,
                qd: qd0,
                qdd,
            },
            dt,
            substeps: substeps.max(1),
        }
    }

    /// Advances one control period with `tau` held constant. On a non-finite
    /// result the state is left unchanged.
    #[inline]
    pub fn step(&mut self, tau: &Vector2<f64>) -> Result<(), IntegrationError> {
        let h = self.dt / self.substeps as f64;
        let (mut q, mut qd) = (self.state.q, self.state.qd);
        for _ in 0..self.substeps {
            let (qn, vn) = rk4_step(&self.model, &q, &qd, tau, h).ok_or(IntegrationError)?;
            q = qn;
            qd = vn;
        }
        let qdd = self
            .model
            .forward_dynamics(&q, &qd, tau)
            .ok_or(IntegrationError)?;
        self.state = PlantState { q, qd, qdd };
        Ok(())
    }
}
