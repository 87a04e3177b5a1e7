//! Damped-least-squares inverse kinematics on MuJoCo's site Jacobians.

use std::sync::Arc;

use mujoco_rs::prelude::*;

use crate::robot::ARM_JOINTS;

/// What the solver needs of the arm: its joints' addresses and limits, the tool centre point's
/// site, and the posture redundant motion is pulled toward.
#[derive(Debug, Clone, Copy)]
pub struct ArmChain {
    pub qpos_adr: [usize; ARM_JOINTS],
    pub dof_adr: [usize; ARM_JOINTS],
    pub range: [[f64; 2]; ARM_JOINTS],
    pub tcp_site: usize,
    pub posture: [f64; ARM_JOINTS],
}

/// Damping of the least-squares step (larger: slower but safer near singularities).
const DAMPING: f64 = 0.05;
/// Gain pulling redundant motion (the null space) toward the home posture.
const POSTURE_GAIN: f64 = 0.05;
/// Largest joint change per iteration (rad).
const MAX_STEP_RAD: f64 = 0.2;

/// Solves for arm joint angles that put the tool centre point at a position with the hand
/// pointing straight down, the fingers closing along world y.
pub struct Ik {
    data: MjData<Arc<MjModel>>,
    qpos_adr: [usize; ARM_JOINTS],
    dof_adr: [usize; ARM_JOINTS],
    range: [[f64; 2]; ARM_JOINTS],
    posture: [f64; ARM_JOINTS],
    tcp_site: usize,
    nv: usize,
}

impl Ik {
    pub fn new(model: Arc<MjModel>, arm: ArmChain) -> Ik {
        let nv = model.ffi().nv as usize;
        Ik {
            data: MjData::new(model),
            qpos_adr: arm.qpos_adr,
            dof_adr: arm.dof_adr,
            range: arm.range,
            posture: arm.posture,
            tcp_site: arm.tcp_site,
            nv,
        }
    }

    fn set_arm(&mut self, q: &[f64; ARM_JOINTS]) {
        let qpos = self.data.qpos_mut();
        for i in 0..ARM_JOINTS {
            qpos[self.qpos_adr[i]] = q[i];
        }
        self.data.kinematics();
        self.data.com_pos();
    }

    /// The TCP position for joint angles `q`.
    pub fn tcp_position(&mut self, q: &[f64; ARM_JOINTS]) -> [f64; 3] {
        self.set_arm(q);
        self.data.site_xpos()[self.tcp_site]
    }

    /// Iterates from `q_start` toward `target_m`; returns the best joint angles found.
    pub fn solve(&mut self, q_start: &[f64; ARM_JOINTS], target_m: [f64; 3], max_iterations: u32) -> [f64; ARM_JOINTS] {
        let mut q = *q_start;
        self.set_arm(&q);
        // Both yaw choices grip the same way; keep the one the hand is nearest to.
        let hand_y_sign = self.data.site_xmat()[self.tcp_site][4].signum();
        let desired = [[-hand_y_sign, 0.0, 0.0], [0.0, hand_y_sign, 0.0], [0.0, 0.0, -1.0]];
        for _ in 0..max_iterations {
            self.set_arm(&q);
            let position = self.data.site_xpos()[self.tcp_site];
            let xmat = self.data.site_xmat()[self.tcp_site];
            let mut error = [0.0; 6];
            for axis in 0..3 {
                error[axis] = target_m[axis] - position[axis];
            }
            // Orientation error: half the sum of cross products of current and desired axes.
            for column in 0..3 {
                let current = [xmat[column], xmat[3 + column], xmat[6 + column]];
                let cross = cross3(&current, &desired[column]);
                for axis in 0..3 {
                    error[3 + axis] += 0.5 * cross[axis];
                }
            }
            let error_norm = error.iter().map(|e| e * e).sum::<f64>().sqrt();
            if error_norm < 1e-6 {
                break;
            }
            let (jacp, jacr) = self.data.jac_site(true, true, self.tcp_site);
            let mut jac = [[0.0; ARM_JOINTS]; 6];
            for row in 0..3 {
                for j in 0..ARM_JOINTS {
                    jac[row][j] = jacp[row * self.nv + self.dof_adr[j]];
                    jac[3 + row][j] = jacr[row * self.nv + self.dof_adr[j]];
                }
            }
            let step = dls_step(&jac, &error, &q, &self.posture);
            let step_norm = step.iter().map(|s| s * s).sum::<f64>().sqrt();
            let scale = if step_norm > MAX_STEP_RAD { MAX_STEP_RAD / step_norm } else { 1.0 };
            for j in 0..ARM_JOINTS {
                q[j] = (q[j] + scale * step[j]).clamp(self.range[j][0], self.range[j][1]);
            }
        }
        q
    }
}

/// dq = J^T (J J^T + l^2 I)^-1 e + (I - J^+ J) k (q_posture - q).
fn dls_step(jac: &[[f64; ARM_JOINTS]; 6], error: &[f64; 6], q: &[f64; ARM_JOINTS], posture: &[f64; ARM_JOINTS]) -> [f64; ARM_JOINTS] {
    let mut jjt = [[0.0; 6]; 6];
    for r in 0..6 {
        for c in 0..6 {
            jjt[r][c] = (0..ARM_JOINTS).map(|k| jac[r][k] * jac[c][k]).sum::<f64>();
        }
        jjt[r][r] += DAMPING * DAMPING;
    }
    let task_space = solve6(jjt, *error);
    let mut step = [0.0; ARM_JOINTS];
    for j in 0..ARM_JOINTS {
        step[j] = (0..6).map(|r| jac[r][j] * task_space[r]).sum();
    }
    // Null-space posture term: z - J^+ (J z) with z the posture pull.
    let mut pull = [0.0; ARM_JOINTS];
    for j in 0..ARM_JOINTS {
        pull[j] = POSTURE_GAIN * (posture[j] - q[j]);
    }
    let mut jz = [0.0; 6];
    for r in 0..6 {
        jz[r] = (0..ARM_JOINTS).map(|k| jac[r][k] * pull[k]).sum();
    }
    let back = solve6(jjt, jz);
    for j in 0..ARM_JOINTS {
        step[j] += pull[j] - (0..6).map(|r| jac[r][j] * back[r]).sum::<f64>();
    }
    step
}

/// Solves a 6x6 linear system by Gaussian elimination with partial pivoting.
fn solve6(mut a: [[f64; 6]; 6], mut b: [f64; 6]) -> [f64; 6] {
    for col in 0..6 {
        let pivot = (col..6).max_by(|&i, &j| a[i][col].abs().total_cmp(&a[j][col].abs())).unwrap_or(col);
        a.swap(col, pivot);
        b.swap(col, pivot);
        let diagonal = a[col][col];
        if diagonal.abs() < 1e-12 {
            continue;
        }
        for row in col + 1..6 {
            let factor = a[row][col] / diagonal;
            for k in col..6 {
                a[row][k] -= factor * a[col][k];
            }
            b[row] -= factor * b[col];
        }
    }
    let mut x = [0.0; 6];
    for row in (0..6).rev() {
        let sum: f64 = (row + 1..6).map(|k| a[row][k] * x[k]).sum();
        x[row] = if a[row][row].abs() < 1e-12 { 0.0 } else { (b[row] - sum) / a[row][row] };
    }
    x
}

fn cross3(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solve6_matches_a_known_system() {
        let mut a = [[0.0; 6]; 6];
        for i in 0..6 {
            a[i][i] = 2.0;
            if i + 1 < 6 {
                a[i][i + 1] = 1.0;
            }
        }
        let x_true = [1.0, -2.0, 3.0, 0.5, -1.5, 2.5];
        let mut b = [0.0; 6];
        for r in 0..6 {
            b[r] = (0..6).map(|c| a[r][c] * x_true[c]).sum();
        }
        let x = solve6(a, b);
        for i in 0..6 {
            assert!((x[i] - x_true[i]).abs() < 1e-9, "{x:?}");
        }
    }
}
