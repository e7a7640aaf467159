//! A symmetric a×a matrix stored in column panels of [`WIDTH`] columns: panel b holds columns
//! `WIDTH·b ..` of every row, row after row, so one sweep down a panel reads and writes P in
//! address order (the EKF's pass over P, [`super::WeightEkf::prepare`], sweeps panel by panel).
//! The last panel is padded with zero columns.

/// Columns per panel: one 64-byte cache line of f64, two AVX2 registers.
pub const WIDTH: usize = 8;

#[derive(Debug, Clone, PartialEq)]
pub struct PanelMatrix {
    a: usize,
    data: Vec<f64>,
}

impl PanelMatrix {
    /// The a×a zero matrix.
    pub fn zeros(a: usize) -> Self {
        PanelMatrix {
            a,
            data: vec![0.0; padded(a) * a],
        }
    }

    /// a rounded up to whole panels: the length of a row of N or M that a panel sweep reads.
    pub fn padded_len(&self) -> usize {
        padded(self.a)
    }

    fn index(&self, r: usize, c: usize) -> usize {
        (c / WIDTH) * self.a * WIDTH + r * WIDTH + c % WIDTH
    }

    pub fn get(&self, r: usize, c: usize) -> f64 {
        self.data[self.index(r, c)]
    }

    /// Sets entry (r, c) and its mirror (c, r).
    pub fn set_symmetric(&mut self, r: usize, c: usize, value: f64) {
        let (i, j) = (self.index(r, c), self.index(c, r));
        self.data[i] = value;
        self.data[j] = value;
    }

    /// P ← P + q·I.
    pub fn add_to_diagonal(&mut self, q: f64) {
        for i in 0..self.a {
            let k = self.index(i, i);
            self.data[k] += q;
        }
    }

    /// P ← scale·I.
    pub fn set_identity(&mut self, scale: f64) {
        self.data.fill(0.0);
        self.add_to_diagonal(scale);
    }

    /// The panels in order, each `a` rows of [`WIDTH`] entries.
    pub fn panels_mut(&mut self) -> std::slice::ChunksExactMut<'_, f64> {
        self.data.chunks_exact_mut(self.a * WIDTH)
    }

    /// Row-major copy of the a×a matrix.
    pub fn to_row_major(&self) -> Vec<f64> {
        let a = self.a;
        (0..a * a).map(|i| self.get(i / a, i % a)).collect()
    }
}

fn padded(a: usize) -> usize {
    a.div_ceil(WIDTH) * WIDTH
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn entries_land_where_the_panels_say_and_read_back_row_major() {
        let a = 11;
        let mut p = PanelMatrix::zeros(a);
        assert_eq!(p.padded_len(), 16);
        for r in 0..a {
            for c in r..a {
                p.set_symmetric(r, c, (100 * r + c) as f64);
            }
        }
        // Row 3, column 9 is in the second panel, its fourth row, second column.
        assert_eq!(p.data[a * WIDTH + 3 * WIDTH + 1], 309.0);
        let rows = p.to_row_major();
        for r in 0..a {
            for c in 0..a {
                assert_eq!(rows[r * a + c], (100 * r.min(c) + r.max(c)) as f64);
            }
        }
        // The padding columns of the last panel stay zero.
        let last = p.panels_mut().last().unwrap();
        assert!(last.chunks_exact(WIDTH).all(|row| row[3..] == [0.0; 5]));
    }

    #[test]
    fn identity_and_diagonal() {
        let mut p = PanelMatrix::zeros(9);
        p.set_identity(2.0);
        p.add_to_diagonal(0.5);
        let rows = p.to_row_major();
        for r in 0..9 {
            for c in 0..9 {
                assert_eq!(rows[r * 9 + c], if r == c { 2.5 } else { 0.0 });
            }
        }
    }
}
