//! The dense row-major f32 matrix `Tensor` and its seeded initializers.
//!
//! A row is one packed item (a body, an edge, a graph or a sample); columns are channels.

use crate::error::{Result, Shape, TensorError};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};

/// Dense `rows × cols` matrix of f32 in row-major order.
#[derive(Clone, Debug, PartialEq)]
pub struct Tensor {
    rows: usize,
    cols: usize,
    data: Vec<f32>,
}

impl Tensor {
    /// Wraps `data` (row-major, length `rows * cols`).
    pub fn from_vec(rows: usize, cols: usize, data: Vec<f32>) -> Result<Self> {
        if data.len() != rows * cols {
            return Err(TensorError::DataLength {
                op: "Tensor::from_vec",
                len: data.len(),
                shape: Shape(rows, cols),
            });
        }
        Ok(Self { rows, cols, data })
    }

    /// Copies `data` (row-major, length `rows * cols`).
    pub fn from_slice(rows: usize, cols: usize, data: &[f32]) -> Result<Self> {
        Self::from_vec(rows, cols, data.to_vec())
    }

    /// All zeros.
    pub fn zeros(rows: usize, cols: usize) -> Self {
        Self::full(rows, cols, 0.0)
    }

    /// Every entry equal to `value`.
    pub fn full(rows: usize, cols: usize, value: f32) -> Self {
        Self {
            rows,
            cols,
            data: vec![value; rows * cols],
        }
    }

    /// The `n × n` identity.
    pub fn eye(n: usize) -> Self {
        let mut t = Self::zeros(n, n);
        for i in 0..n {
            t.data[i * n + i] = 1.0;
        }
        t
    }

    /// Normal(0, std²) truncated to ±2·std by rejection (the TD-MPC2 weight initializer
    /// with std 0.02).
    pub fn trunc_normal<R: Rng + ?Sized>(rows: usize, cols: usize, std: f32, rng: &mut R) -> Self {
        let data = (0..rows * cols)
            .map(|_| {
                loop {
                    let z: f32 = StandardNormal.sample(rng);
                    if z.abs() <= 2.0 {
                        break z * std;
                    }
                }
            })
            .collect();
        Self { rows, cols, data }
    }

    /// Normal(0, std²), untruncated.
    pub fn normal<R: Rng + ?Sized>(rows: usize, cols: usize, std: f32, rng: &mut R) -> Self {
        let data = (0..rows * cols)
            .map(|_| {
                let z: f32 = StandardNormal.sample(rng);
                z * std
            })
            .collect();
        Self { rows, cols, data }
    }

    /// Uniform on `[low, high)`.
    pub fn uniform<R: Rng + ?Sized>(
        rows: usize,
        cols: usize,
        low: f32,
        high: f32,
        rng: &mut R,
    ) -> Self {
        let data = (0..rows * cols)
            .map(|_| rng.random_range(low..high))
            .collect();
        Self { rows, cols, data }
    }

    /// Xavier (Glorot) uniform for a weight of shape `fan_in × fan_out`:
    /// U(±sqrt(6 / (fan_in + fan_out))).
    pub fn xavier_uniform<R: Rng + ?Sized>(fan_in: usize, fan_out: usize, rng: &mut R) -> Self {
        let a = (6.0 / (fan_in + fan_out).max(1) as f32).sqrt();
        Self::uniform(fan_in, fan_out, -a, a, rng)
    }

    /// Kaiming (He) normal for a weight of shape `fan_in × fan_out`, ReLU gain:
    /// N(0, 2 / fan_in).
    pub fn kaiming_normal<R: Rng + ?Sized>(fan_in: usize, fan_out: usize, rng: &mut R) -> Self {
        let std = (2.0 / fan_in.max(1) as f32).sqrt();
        Self::normal(fan_in, fan_out, std, rng)
    }

    /// Kaiming (He) uniform for a weight of shape `fan_in × fan_out`, ReLU gain:
    /// U(±sqrt(6 / fan_in)).
    pub fn kaiming_uniform<R: Rng + ?Sized>(fan_in: usize, fan_out: usize, rng: &mut R) -> Self {
        let a = (6.0 / fan_in.max(1) as f32).sqrt();
        Self::uniform(fan_in, fan_out, -a, a, rng)
    }

    /// Number of rows.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Number of columns.
    pub fn cols(&self) -> usize {
        self.cols
    }

    /// `(rows, cols)`.
    pub fn shape(&self) -> (usize, usize) {
        (self.rows, self.cols)
    }

    /// Number of entries.
    pub fn len(&self) -> usize {
        self.data.len()
    }

    /// Whether the tensor has no entries.
    pub fn is_empty(&self) -> bool {
        self.data.is_empty()
    }

    /// Row-major entries.
    pub fn data(&self) -> &[f32] {
        &self.data
    }

    /// Row-major entries, mutable.
    pub fn data_mut(&mut self) -> &mut [f32] {
        &mut self.data
    }

    /// The entries as a vector.
    pub fn into_vec(self) -> Vec<f32> {
        self.data
    }

    /// Entry `(r, c)`; `None` outside the shape.
    pub fn get(&self, r: usize, c: usize) -> Option<f32> {
        (r < self.rows && c < self.cols).then(|| self.data[r * self.cols + c])
    }

    /// Row `r` as a slice; `None` outside the shape.
    pub fn row(&self, r: usize) -> Option<&[f32]> {
        (r < self.rows).then(|| &self.data[r * self.cols..(r + 1) * self.cols])
    }

    /// Sets every entry to zero.
    pub fn fill_zero(&mut self) {
        self.data.fill(0.0);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn from_vec_rejects_wrong_length_naming_the_shape() {
        let err = Tensor::from_vec(2, 3, vec![0.0; 5]).unwrap_err();
        assert_eq!(
            err.to_string(),
            "Tensor::from_vec: data of length 5 does not fill shape [2 x 3]"
        );
    }

    #[test]
    fn trunc_normal_is_seeded_and_truncated() {
        let a = Tensor::trunc_normal(64, 64, 0.02, &mut ChaCha8Rng::seed_from_u64(1));
        let b = Tensor::trunc_normal(64, 64, 0.02, &mut ChaCha8Rng::seed_from_u64(1));
        assert_eq!(a, b);
        assert!(a.data().iter().all(|x| x.abs() <= 0.04));
        let var = a.data().iter().map(|x| x * x).sum::<f32>() / a.len() as f32;
        // Variance of a standard normal truncated at ±2 is about 0.774.
        assert!(
            (var / (0.02 * 0.02) - 0.774).abs() < 0.05,
            "variance ratio {}",
            var / 4e-4
        );
    }

    #[test]
    fn xavier_and_kaiming_bounds() {
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        let x = Tensor::xavier_uniform(10, 20, &mut rng);
        let a = (6.0f32 / 30.0).sqrt();
        assert!(x.data().iter().all(|v| v.abs() <= a));
        let k = Tensor::kaiming_uniform(24, 8, &mut rng);
        let a = (6.0f32 / 24.0).sqrt();
        assert!(k.data().iter().all(|v| v.abs() <= a));
        let n = Tensor::kaiming_normal(200, 50, &mut rng);
        let var = n.data().iter().map(|x| x * x).sum::<f32>() / n.len() as f32;
        assert!((var / 0.01 - 1.0).abs() < 0.1);
    }
}
