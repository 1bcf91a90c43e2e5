//! Dense row-major arrays: [`Matrix`] (2-D) and [`Stack`] (a run of equal-shape matrices, 3-D).

use faer::MatRef;
use serde::{Deserialize, Serialize};

use crate::error::{Error, Shape};

/// Serde for `Vec<f64>`: a plain sequence for human-readable formats (JSON), one block of
/// little-endian bytes for binary ones (bincode), which encodes and decodes several times
/// faster than one varint-framed element at a time.
mod f64_le {
    use serde::de::{Error as _, SeqAccess, Visitor};
    use serde::{Deserializer, Serialize, Serializer};

    pub(super) fn serialize<S: Serializer>(v: &[f64], s: S) -> Result<S::Ok, S::Error> {
        if s.is_human_readable() {
            return v.serialize(s);
        }
        let mut bytes = Vec::with_capacity(v.len() * 8);
        for x in v {
            bytes.extend_from_slice(&x.to_le_bytes());
        }
        s.serialize_bytes(&bytes)
    }

    struct F64s;

    impl<'de> Visitor<'de> for F64s {
        type Value = Vec<f64>;

        fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.write_str("float64 values as a sequence or as little-endian bytes")
        }

        fn visit_bytes<E: serde::de::Error>(self, b: &[u8]) -> Result<Vec<f64>, E> {
            if !b.len().is_multiple_of(8) {
                return Err(E::custom(format!(
                    "{} bytes is not a whole number of float64",
                    b.len()
                )));
            }
            let mut out = Vec::with_capacity(b.len() / 8);
            for c in b.chunks_exact(8) {
                let mut a = [0u8; 8];
                a.copy_from_slice(c);
                out.push(f64::from_le_bytes(a));
            }
            Ok(out)
        }

        fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> Result<Vec<f64>, A::Error> {
            // Cap the preallocation: a corrupt length hint must not reserve memory.
            let mut out = Vec::with_capacity(seq.size_hint().unwrap_or(0).min(1 << 16));
            while let Some(x) = seq.next_element()? {
                out.push(x);
            }
            Ok(out)
        }
    }

    pub(super) fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<f64>, D::Error> {
        if d.is_human_readable() {
            d.deserialize_seq(F64s)
        } else {
            d.deserialize_bytes(F64s).map_err(D::Error::custom)
        }
    }
}

fn checked_len(what: &str, shape: &[usize]) -> Result<usize, Error> {
    shape.iter().try_fold(1usize, |acc, &d| acc.checked_mul(d)).ok_or_else(|| {
        Error::ShapeOverflow { what: what.to_string(), shape: Shape(shape.to_vec()) }
    })
}

fn check_len(what: &str, shape: &[usize], found: usize) -> Result<(), Error> {
    let expected = checked_len(what, shape)?;
    if expected == found {
        Ok(())
    } else {
        Err(Error::DataLength {
            what: what.to_string(),
            shape: Shape(shape.to_vec()),
            expected,
            found,
        })
    }
}

/// A dense `rows x cols` matrix of `f64`, stored row-major (row `i` is
/// `data[i * cols..(i + 1) * cols]`); in a [`Dataset`](crate::Dataset) rows are samples.
///
/// View it with faer as `faer::MatRef::from_row_major_slice(m.as_slice(), m.rows(), m.cols())`.
/// The length invariant `data.len() == rows * cols` always holds (also after deserializing).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "MatrixRepr")]
pub struct Matrix {
    rows: usize,
    cols: usize,
    #[serde(serialize_with = "f64_le::serialize")]
    data: Vec<f64>,
}

#[derive(Deserialize)]
struct MatrixRepr {
    rows: usize,
    cols: usize,
    #[serde(deserialize_with = "f64_le::deserialize")]
    data: Vec<f64>,
}

impl TryFrom<MatrixRepr> for Matrix {
    type Error = Error;
    fn try_from(r: MatrixRepr) -> Result<Self, Error> {
        Matrix::new(r.rows, r.cols, r.data)
    }
}

impl Matrix {
    /// The matrix as a faer view, without copying: the form matrices take across the
    /// crates of this workspace.
    pub fn view(&self) -> MatRef<'_, f64> {
        MatRef::from_row_major_slice(&self.data, self.rows, self.cols)
    }

    /// A `rows x cols` matrix from row-major `data`.
    ///
    /// # Errors
    /// [`Error::DataLength`] if `data.len() != rows * cols`, [`Error::ShapeOverflow`] if the
    /// product overflows.
    pub fn new(rows: usize, cols: usize, data: Vec<f64>) -> Result<Matrix, Error> {
        check_len("Matrix", &[rows, cols], data.len())?;
        Ok(Matrix { rows, cols, data })
    }

    /// A `rows x cols` matrix of zeros.
    ///
    /// # Panics
    /// If `rows * cols` overflows `usize` (the allocation could not succeed anyway).
    pub fn zeros(rows: usize, cols: usize) -> Matrix {
        let len = rows
            .checked_mul(cols)
            .unwrap_or_else(|| panic!("Matrix::zeros({rows}, {cols}) overflows"));
        Matrix { rows, cols, data: vec![0.0; len] }
    }

    /// A matrix from equal-length rows.
    ///
    /// # Errors
    /// [`Error::DataLength`] if the rows differ in length.
    pub fn from_rows<R: AsRef<[f64]>>(rows: &[R]) -> Result<Matrix, Error> {
        let cols = rows.first().map_or(0, |r| r.as_ref().len());
        let mut data = Vec::with_capacity(rows.len() * cols);
        for r in rows {
            let r = r.as_ref();
            if r.len() != cols {
                return Err(Error::DataLength {
                    what: "Matrix::from_rows".into(),
                    shape: Shape(vec![rows.len(), cols]),
                    expected: cols,
                    found: r.len(),
                });
            }
            data.extend_from_slice(r);
        }
        Matrix::new(rows.len(), cols, data)
    }

    /// Number of rows (samples).
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Number of columns.
    pub fn cols(&self) -> usize {
        self.cols
    }

    /// `[rows, cols]`.
    pub fn shape(&self) -> [usize; 2] {
        [self.rows, self.cols]
    }

    /// All values, row-major.
    pub fn as_slice(&self) -> &[f64] {
        &self.data
    }

    /// All values, row-major, mutable.
    pub fn as_mut_slice(&mut self) -> &mut [f64] {
        &mut self.data
    }

    /// Row `i`.
    ///
    /// # Panics
    /// If `i >= rows()`.
    pub fn row(&self, i: usize) -> &[f64] {
        assert!(i < self.rows, "row {i} out of range for a matrix with {} rows", self.rows);
        &self.data[i * self.cols..(i + 1) * self.cols]
    }

    /// Row `i`, mutable.
    ///
    /// # Panics
    /// If `i >= rows()`.
    pub fn row_mut(&mut self, i: usize) -> &mut [f64] {
        assert!(i < self.rows, "row {i} out of range for a matrix with {} rows", self.rows);
        &mut self.data[i * self.cols..(i + 1) * self.cols]
    }

    /// Element `(i, j)`.
    ///
    /// # Panics
    /// If out of range.
    pub fn get(&self, i: usize, j: usize) -> f64 {
        assert!(j < self.cols, "column {j} out of range for a matrix with {} columns", self.cols);
        self.row(i)[j]
    }

    /// The values, row-major, consuming the matrix.
    pub fn into_vec(self) -> Vec<f64> {
        self.data
    }

    /// The matrix made of rows `idx` (in that order; repeats allowed).
    ///
    /// # Panics
    /// If an index is `>= rows()`.
    pub fn select_rows(&self, idx: &[usize]) -> Matrix {
        let mut data = Vec::with_capacity(idx.len() * self.cols);
        for &i in idx {
            data.extend_from_slice(self.row(i));
        }
        Matrix { rows: idx.len(), cols: self.cols, data }
    }
}

/// `len` matrices of shape `rows x cols`, each row-major, stored one after the other:
/// the numpy array of shape `(len, rows, cols)` in C order (e.g. one Jacobian `J(x_n)` per sample).
///
/// Matrix `k` is `data[k * rows * cols..(k + 1) * rows * cols]`; view it with faer as
/// `faer::MatRef::from_row_major_slice(s.matrix(k), s.rows(), s.cols())`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "StackRepr")]
pub struct Stack {
    len: usize,
    rows: usize,
    cols: usize,
    #[serde(serialize_with = "f64_le::serialize")]
    data: Vec<f64>,
}

#[derive(Deserialize)]
struct StackRepr {
    len: usize,
    rows: usize,
    cols: usize,
    #[serde(deserialize_with = "f64_le::deserialize")]
    data: Vec<f64>,
}

impl TryFrom<StackRepr> for Stack {
    type Error = Error;
    fn try_from(r: StackRepr) -> Result<Self, Error> {
        Stack::new(r.len, r.rows, r.cols, r.data)
    }
}

impl Stack {
    /// The stack as a borrowed view, without copying: the form stacks of per-sample
    /// matrices (Jacobians, projectors) take across the crates of this workspace.
    pub fn view(&self) -> StackRef<'_> {
        StackRef { len: self.len, rows: self.rows, cols: self.cols, data: &self.data }
    }

    /// `len` matrices `rows x cols` from contiguous row-major `data`.
    ///
    /// # Errors
    /// [`Error::DataLength`] if `data.len() != len * rows * cols`, [`Error::ShapeOverflow`]
    /// if the product overflows.
    pub fn new(len: usize, rows: usize, cols: usize, data: Vec<f64>) -> Result<Stack, Error> {
        check_len("Stack", &[len, rows, cols], data.len())?;
        Ok(Stack { len, rows, cols, data })
    }

    /// `len` zero matrices of shape `rows x cols`.
    ///
    /// # Panics
    /// If `len * rows * cols` overflows `usize`.
    pub fn zeros(len: usize, rows: usize, cols: usize) -> Stack {
        let n = len
            .checked_mul(rows)
            .and_then(|v| v.checked_mul(cols))
            .unwrap_or_else(|| panic!("Stack::zeros({len}, {rows}, {cols}) overflows"));
        Stack { len, rows, cols, data: vec![0.0; n] }
    }

    /// Number of matrices.
    pub fn len(&self) -> usize {
        self.len
    }

    /// `true` if the stack holds no matrices.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Rows of each matrix.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Columns of each matrix.
    pub fn cols(&self) -> usize {
        self.cols
    }

    /// `[len, rows, cols]`.
    pub fn shape(&self) -> [usize; 3] {
        [self.len, self.rows, self.cols]
    }

    /// Matrix `k`, row-major (`rows * cols` values).
    ///
    /// # Panics
    /// If `k >= len()`.
    pub fn matrix(&self, k: usize) -> &[f64] {
        assert!(k < self.len, "matrix {k} out of range for a stack of {}", self.len);
        let m = self.rows * self.cols;
        &self.data[k * m..(k + 1) * m]
    }

    /// Matrix `k`, row-major, mutable.
    ///
    /// # Panics
    /// If `k >= len()`.
    pub fn matrix_mut(&mut self, k: usize) -> &mut [f64] {
        assert!(k < self.len, "matrix {k} out of range for a stack of {}", self.len);
        let m = self.rows * self.cols;
        &mut self.data[k * m..(k + 1) * m]
    }

    /// All values (C order of the `(len, rows, cols)` array).
    pub fn as_slice(&self) -> &[f64] {
        &self.data
    }

    /// All values, mutable.
    pub fn as_mut_slice(&mut self) -> &mut [f64] {
        &mut self.data
    }

    /// The values, consuming the stack.
    pub fn into_vec(self) -> Vec<f64> {
        self.data
    }

    /// The stack made of matrices `idx` (in that order; repeats allowed).
    ///
    /// # Panics
    /// If an index is `>= len()`.
    pub fn select(&self, idx: &[usize]) -> Stack {
        let mut data = Vec::with_capacity(idx.len() * self.rows * self.cols);
        for &k in idx {
            data.extend_from_slice(self.matrix(k));
        }
        Stack { len: idx.len(), rows: self.rows, cols: self.cols, data }
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used)]
mod tests {
    use super::*;

    #[test]
    fn matrix_rows_are_row_major() {
        let m = Matrix::new(2, 3, vec![1., 2., 3., 4., 5., 6.]).unwrap();
        assert_eq!(m.row(1), &[4., 5., 6.]);
        assert_eq!(m.get(0, 2), 3.0);
        assert_eq!(m.select_rows(&[1, 1, 0]).as_slice(), &[4., 5., 6., 4., 5., 6., 1., 2., 3.]);
        assert_eq!(Matrix::from_rows(&[[1., 2., 3.], [4., 5., 6.]]).unwrap(), m);
    }

    #[test]
    fn matrix_rejects_wrong_length_and_overflow() {
        assert!(matches!(
            Matrix::new(2, 3, vec![0.0; 5]),
            Err(Error::DataLength { expected: 6, found: 5, .. })
        ));
        assert!(matches!(Matrix::new(usize::MAX, 2, vec![]), Err(Error::ShapeOverflow { .. })));
        assert!(matches!(
            Matrix::from_rows(&[vec![1.0, 2.0], vec![1.0]]),
            Err(Error::DataLength { .. })
        ));
    }

    #[test]
    fn json_keeps_numbers_readable_and_round_trips() {
        let m = Matrix::new(1, 2, vec![0.5, -2.0]).unwrap();
        let j = serde_json::to_string(&m).unwrap();
        assert_eq!(j, r#"{"rows":1,"cols":2,"data":[0.5,-2.0]}"#);
        assert_eq!(serde_json::from_str::<Matrix>(&j).unwrap(), m);
        // The length invariant holds for deserialized values too.
        assert!(serde_json::from_str::<Matrix>(r#"{"rows":2,"cols":2,"data":[1.0]}"#).is_err());
    }

    #[test]
    fn bincode_stores_values_as_one_little_endian_block() {
        let m = Matrix::new(1, 2, vec![0.5, -2.0]).unwrap();
        let b = bincode::serde::encode_to_vec(&m, bincode::config::standard()).unwrap();
        // rows, cols, byte length (varints), then the raw values.
        let mut expect = vec![1u8, 2, 16];
        expect.extend_from_slice(&0.5f64.to_le_bytes());
        expect.extend_from_slice(&(-2.0f64).to_le_bytes());
        assert_eq!(b, expect);
        let (back, _): (Matrix, usize) =
            bincode::serde::borrow_decode_from_slice(&b, bincode::config::standard()).unwrap();
        assert_eq!(back, m);
        // A byte count that is not a multiple of 8 is refused.
        let bad = [1u8, 1, 7, 0, 0, 0, 0, 0, 0, 0];
        assert!(bincode::serde::borrow_decode_from_slice::<Matrix, _>(
            &bad,
            bincode::config::standard()
        )
        .is_err());
    }

    #[test]
    fn stack_matrices_are_contiguous() {
        let s = Stack::new(2, 1, 2, vec![1., 2., 3., 4.]).unwrap();
        assert_eq!(s.matrix(1), &[3., 4.]);
        assert_eq!(s.select(&[1]).as_slice(), &[3., 4.]);
        assert!(matches!(Stack::new(2, 2, 2, vec![0.0; 7]), Err(Error::DataLength { .. })));
        let mut z = Stack::zeros(3, 2, 2);
        z.matrix_mut(2)[3] = 1.0;
        assert_eq!(z.as_slice()[11], 1.0);
    }
}

/// A borrowed [`Stack`]: `len` row-major `rows x cols` matrices one after the other, e.g.
/// the Jacobians `J(x_n)` of N samples or their projectors `N̂_n`. A numpy array of shape
/// `(len, rows, cols)` in C order is one without a copy.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StackRef<'a> {
    len: usize,
    rows: usize,
    cols: usize,
    data: &'a [f64],
}

impl<'a> StackRef<'a> {
    /// `len` matrices `rows x cols` over contiguous row-major `data`.
    ///
    /// # Errors
    /// [`Error::DataLength`] if `data.len() != len * rows * cols`, [`Error::ShapeOverflow`]
    /// if the product overflows.
    pub fn new(data: &'a [f64], len: usize, rows: usize, cols: usize) -> Result<Self, Error> {
        check_len("StackRef", &[len, rows, cols], data.len())?;
        Ok(StackRef { len, rows, cols, data })
    }

    /// Number of matrices.
    pub fn len(&self) -> usize {
        self.len
    }

    /// `true` if the stack holds no matrices.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Rows of each matrix.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// Columns of each matrix.
    pub fn cols(&self) -> usize {
        self.cols
    }

    /// `[len, rows, cols]`.
    pub fn shape(&self) -> [usize; 3] {
        [self.len, self.rows, self.cols]
    }

    /// Matrix `k`, row-major.
    ///
    /// # Panics
    /// If `k >= len()`.
    pub fn block(&self, k: usize) -> &'a [f64] {
        let size = self.rows * self.cols;
        &self.data[k * size..(k + 1) * size]
    }

    /// Matrix `k` as a faer view.
    ///
    /// # Panics
    /// If `k >= len()`.
    pub fn matrix(&self, k: usize) -> MatRef<'a, f64> {
        MatRef::from_row_major_slice(self.block(k), self.rows, self.cols)
    }

    /// All entries, row-major, matrix after matrix.
    pub fn as_slice(&self) -> &'a [f64] {
        self.data
    }
}
