//! Row-sparse ("lazy") Adam for one `[N, D]` array whose gradients touch few rows per step.
//!
//! Not the same math as [`crate::optim::Adam`]: dense Adam decays the moments of every row at
//! every step and keeps moving rows with a zero gradient by their momentum
//! (`x -= lr m_hat / (sqrt(v_hat) + eps)` with `m` decaying), while this optimiser, like
//! PyTorch's `SparseAdam`, updates the moments and values of the rows that have a gradient this
//! step only; other rows keep their values and moments unchanged. Bias corrections use the
//! global step count, as `SparseAdam`. The cost per step is proportional to the touched rows,
//! not to N.

use crate::contrib::RowGrad;
use crate::error::SplatError;

/// Lazy Adam state for one `[N, D]` array.
#[derive(Clone, Debug)]
pub struct RowSparseAdam {
    /// First-moment decay.
    pub beta1: f32,
    /// Second-moment decay.
    pub beta2: f32,
    /// Denominator epsilon.
    pub eps: f32,
    dim: usize,
    m: Vec<f32>,
    v: Vec<f32>,
    steps: u32,
}

impl RowSparseAdam {
    /// Zero moments for `rows` rows of length `dim`.
    pub fn new(rows: usize, dim: usize, beta1: f32, beta2: f32, eps: f32) -> Self {
        Self {
            beta1,
            beta2,
            eps,
            dim,
            m: vec![0.0; rows * dim],
            v: vec![0.0; rows * dim],
            steps: 0,
        }
    }

    /// Bytes of the moments.
    pub fn memory_bytes(&self) -> usize {
        4 * (self.m.len() + self.v.len())
    }

    /// One step with learning rate `lr`: the rows of `grad` are updated in `values` (`[N, D]`).
    pub fn step(&mut self, values: &mut [f32], grad: &RowGrad, lr: f32) -> Result<(), SplatError> {
        if values.len() != self.m.len() || grad.dim != self.dim {
            return Err(SplatError::Shape {
                name: "row-sparse Adam values",
                expected: self.m.len(),
                actual: values.len(),
            });
        }
        let d = self.dim;
        if let Some(&last) = grad.rows.last()
            && (last as usize + 1) * d > values.len()
        {
            return Err(SplatError::Shape {
                name: "row-sparse Adam gradient rows",
                expected: values.len(),
                actual: (last as usize + 1) * d,
            });
        }
        self.steps += 1;
        let (b1, b2, eps) = (self.beta1, self.beta2, self.eps);
        let bc1 = 1.0 - b1.powi(self.steps as i32);
        let bc2 = 1.0 - b2.powi(self.steps as i32);
        for (&row, g) in grad.rows.iter().zip(grad.values.chunks_exact(d.max(1))) {
            let at = row as usize * d..(row as usize + 1) * d;
            for (((x, m), v), a) in values[at.clone()]
                .iter_mut()
                .zip(&mut self.m[at.clone()])
                .zip(&mut self.v[at])
                .zip(g)
            {
                *m = b1 * *m + (1.0 - b1) * *a;
                *v = b2 * *v + (1.0 - b2) * *a * *a;
                *x -= lr * (*m / bc1) / ((*v / bc2).sqrt() + eps);
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::field::{FieldGrad, GaussianField, Param};
    use crate::optim::{Adam, AdamConfig, GroupConfig, LrSchedule};

    fn dense(field: &GaussianField) -> Adam {
        Adam::new(
            AdamConfig {
                beta1: 0.9,
                beta2: 0.999,
                eps: 1e-15,
                groups: vec![GroupConfig {
                    param: Param::Latent,
                    lr: LrSchedule::constant(0.01),
                    accumulate_steps: 1,
                }],
            },
            field,
        )
    }

    #[test]
    fn equals_dense_adam_when_every_row_has_a_gradient_and_freezes_untouched_rows() {
        let (n, d) = (5, 3);
        let mut field = GaussianField::new(n, 0, d).expect("field");
        for (k, x) in field.latents.iter_mut().enumerate() {
            *x = (k as f32 * 0.37).sin();
        }
        let mut reference = field.clone();
        let mut adam = dense(&field);
        let mut lazy = RowSparseAdam::new(n, d, 0.9, 0.999, 1e-15);
        for step in 0..4u32 {
            let values: Vec<f32> = (0..n * d)
                .map(|k| ((k as u32 * 7 + step * 3) as f32 * 0.11).cos())
                .collect();
            let grad = FieldGrad {
                latents: values.clone(),
                ..FieldGrad::default()
            };
            adam.step(&mut reference, &grad, step).expect("dense");
            let rows = RowGrad {
                dim: d,
                rows: (0..n as u32).collect(),
                values,
            };
            let lr = LrSchedule::constant(0.01).at(step);
            lazy.step(&mut field.latents, &rows, lr).expect("lazy");
        }
        assert_eq!(
            field.latents, reference.latents,
            "all rows touched: same math"
        );
        // Only row 2 touched: every other row keeps its value.
        let before = field.latents.clone();
        let rows = RowGrad {
            dim: d,
            rows: vec![2],
            values: vec![1.0, -1.0, 0.5],
        };
        lazy.step(&mut field.latents, &rows, 0.01).expect("lazy");
        for (k, (a, b)) in field.latents.iter().zip(&before).enumerate() {
            assert_eq!(a == b, k / d != 2, "component {k}");
        }
        let bad = RowGrad {
            dim: d,
            rows: vec![9],
            values: vec![0.0; 3],
        };
        assert!(lazy.step(&mut field.latents, &bad, 0.01).is_err());
    }
}
