//! Rows of bits: the one layout of every success bitmap in the system (a shard's answer, the
//! success matrix, the wire, the matrix file). Row-major, each row `ceil(width / 8)` bytes,
//! column `j` at bit `j % 8` (least significant first) of byte `j / 8`.
//!
//! ```
//! use grasp_core::bits::BitRows;
//! let mut rows = BitRows::new(10);
//! let r = rows.push_row();
//! rows.set(r, 9);
//! assert!(rows.get(0, 9) && !rows.get(0, 8));
//! assert_eq!(rows.as_bytes(), &[0b0000_0000, 0b0000_0010]);
//! assert_eq!(rows.count_in_column(9), 1);
//! ```

/// A bitmap of `rows` rows and `width` columns.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct BitRows {
    width: usize,
    rows: u64,
    bytes: Vec<u8>,
}

/// Bytes that do not make whole rows of the given width.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{got} bytes for {rows} rows of {width} bits, expected {expected}")]
pub struct WrongLength {
    pub rows: u64,
    pub width: usize,
    pub expected: u128,
    pub got: usize,
}

impl BitRows {
    /// Bytes per row for `width` columns.
    pub fn row_bytes(width: usize) -> usize {
        width.div_ceil(8)
    }

    /// No rows yet.
    pub fn new(width: usize) -> BitRows {
        BitRows {
            width,
            rows: 0,
            bytes: Vec::new(),
        }
    }

    /// `rows` rows of zeros.
    pub fn zeroed(rows: u64, width: usize) -> BitRows {
        BitRows {
            width,
            rows,
            bytes: vec![0; rows as usize * Self::row_bytes(width)],
        }
    }

    /// Rows from their bytes, which must be exactly `rows` rows.
    pub fn from_bytes(rows: u64, width: usize, bytes: Vec<u8>) -> Result<BitRows, WrongLength> {
        let expected = u128::from(rows) * Self::row_bytes(width) as u128;
        if bytes.len() as u128 != expected {
            return Err(WrongLength {
                rows,
                width,
                expected,
                got: bytes.len(),
            });
        }
        Ok(BitRows { width, rows, bytes })
    }

    pub fn width(&self) -> usize {
        self.width
    }

    pub fn rows(&self) -> u64 {
        self.rows
    }

    pub fn as_bytes(&self) -> &[u8] {
        &self.bytes
    }

    fn at(&self, row: u64, column: usize) -> (usize, u8) {
        debug_assert!(row < self.rows && column < self.width);
        let byte = row as usize * Self::row_bytes(self.width) + column / 8;
        (byte, 1 << (column % 8))
    }

    pub fn get(&self, row: u64, column: usize) -> bool {
        let (byte, mask) = self.at(row, column);
        self.bytes[byte] & mask != 0
    }

    pub fn set(&mut self, row: u64, column: usize) {
        let (byte, mask) = self.at(row, column);
        self.bytes[byte] |= mask;
    }

    /// Append a row of zeros; returns its index.
    pub fn push_row(&mut self) -> u64 {
        self.bytes
            .resize(self.bytes.len() + Self::row_bytes(self.width), 0);
        self.rows += 1;
        self.rows - 1
    }

    /// Append the rows of `other`, which has the same width.
    pub fn extend(&mut self, other: &BitRows) {
        debug_assert_eq!(self.width, other.width);
        self.bytes.extend_from_slice(&other.bytes);
        self.rows += other.rows;
    }

    /// How many rows have `column` set.
    pub fn count_in_column(&self, column: usize) -> u64 {
        (0..self.rows).filter(|&r| self.get(r, column)).count() as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn layout_and_lengths() {
        let mut rows = BitRows::zeroed(3, 17);
        rows.set(2, 16);
        rows.set(0, 0);
        assert_eq!(rows.as_bytes().len(), 9);
        assert_eq!(rows.as_bytes()[0], 1);
        assert_eq!(rows.as_bytes()[8], 1);
        let copy = BitRows::from_bytes(3, 17, rows.as_bytes().to_vec()).expect("whole rows");
        assert_eq!(copy, rows);
        assert!(BitRows::from_bytes(3, 17, vec![0; 8]).is_err());
        let mut more = BitRows::new(17);
        more.extend(&rows);
        more.push_row();
        assert_eq!(more.rows(), 4);
        assert!(more.get(2, 16) && !more.get(3, 16));
        // No columns: rows without bytes.
        let mut empty = BitRows::new(0);
        empty.push_row();
        assert_eq!((empty.rows(), empty.as_bytes().len()), (1, 0));
    }
}
