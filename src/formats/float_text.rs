//! Floats as text in the product files: the shortest decimal that reads back to the same f64,
//! in scientific form, **byte for byte what `format!("{x:e}")` writes** (the product formats'
//! version stays: a file written before and after this module are the same bytes).
//!
//! `core::fmt` (Grisu with a Dragon fallback) took ~15 % of a run's CPU for the product's 23
//! floats a row. [`zmij`] (Schubfach, by the author of `serde_json`, which depends on it) finds
//! the same shortest digits several times faster, but where two shortest strings are equally
//! near — the double's exact decimal value ends in a 5 just past them — or a bound of its
//! rounding interval is itself short, the two may pick different ones (-784726732281221.3:
//! zmij and ryu end `…212e14`, core `…213e14`; both read back to the same f64). Both cases need
//! a double whose exact decimal expansion is short: `m·2^e` with `m` odd has
//! `digits(m·5^-e) ≥ digits(5^-e)` significant digits when `e < 0`, and a bound
//! `(2M ± 1)·2^(E-1)` at least `digits(5^(1-E))`. With `e < -26`, both exceed the 18 digits a
//! tie or a bound of a ≤ 17-digit string needs, so there the two formatters agree by
//! construction; everything else (integers, halves, numbers with few fractional bits, zero,
//! NaN, ±inf) goes to `core::fmt`. A unit test compares the two on millions of values.

use std::io::{self, Write};

/// The longest text written: sign, 17 digits, point, `e`, exponent sign and three digits.
const LONGEST: usize = 1 + 17 + 1 + 1 + 1 + 3;

/// One line of a text file being built: its fields are formatted in place, and the line goes
/// to the file in one write. A float a write cost a call to `memcpy` of a few bytes per field,
/// a tenth of a product row's CPU.
#[derive(Debug, Clone)]
pub struct TextLine {
    /// Room for the line and one more field; `bytes[..end]` is the line.
    bytes: Vec<u8>,
    end: usize,
}

impl Default for TextLine {
    fn default() -> Self {
        TextLine::new()
    }
}

impl TextLine {
    /// An empty line, with room for a product row.
    pub fn new() -> TextLine {
        TextLine {
            bytes: vec![0; 1024],
            end: 0,
        }
    }

    /// Empties the line for the next one.
    pub fn clear(&mut self) {
        self.end = 0;
    }

    /// The line so far.
    pub fn as_bytes(&self) -> &[u8] {
        &self.bytes[..self.end]
    }

    /// Makes room for `more` bytes past the end.
    fn reserve(&mut self, more: usize) {
        if self.bytes.len() < self.end + more {
            self.bytes.resize(2 * (self.end + more), 0);
        }
    }

    /// Appends the byte `sep` and then `x` as `format!("{x:e}")` would (see the module's note
    /// on why it is the same).
    pub fn push_float(&mut self, sep: u8, x: f64) {
        if !fast_is_exact(x) {
            // Writing to memory does not fail.
            let _ = write!(self, "{}{x:e}", char::from(sep));
            return;
        }
        self.reserve(SCRATCH);
        let mut buffer = zmij::Buffer::new();
        let text = buffer.format_finite(x).as_bytes();
        if let Ok(slot) = <&mut Scratch>::try_from(&mut self.bytes[self.end..self.end + SCRATCH]) {
            slot[0] = sep;
            self.end += to_scientific(text, slot);
        }
    }

    /// Appends the byte `b`.
    pub fn push_byte(&mut self, b: u8) {
        self.reserve(1);
        self.bytes[self.end] = b;
        self.end += 1;
    }
}

impl Write for TextLine {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        self.reserve(buf.len());
        self.bytes[self.end..self.end + buf.len()].copy_from_slice(buf);
        self.end += buf.len();
        Ok(buf.len())
    }

    fn flush(&mut self) -> io::Result<()> {
        Ok(())
    }
}

/// Whether the shortest digits of `x` are unique and no bound of its rounding interval is a
/// candidate: finite, non-zero, and `x = m·2^e` (`m` odd) with `e < -26` (module note).
fn fast_is_exact(x: f64) -> bool {
    let bits = x.to_bits();
    let biased = ((bits >> 52) & 0x7ff) as i32;
    let fraction = bits & ((1 << 52) - 1);
    if biased == 0x7ff {
        return false;
    }
    let (m, e) = if biased == 0 {
        (fraction, -1074)
    } else {
        (fraction | (1 << 52), biased - 1075)
    };
    m != 0 && e + (m.trailing_zeros() as i32) < -26
}

/// Rewrites zmij's text of a finite non-zero float (`-0.00123`, `1.5e-7`, `12.25`, `1e+16`)
/// in `core::fmt`'s scientific form (`-1.23e-3`, `1.5e-7`, `1.225e1`, `1e16`) into `out`,
/// after the separator in `out[0]`; returns the length with it. zmij writes no trailing zeros
/// but the `.0` of a whole number, and its fixed form `0.000ddd` only from 1e-5 up. The few
/// branches follow the text's form, not its bytes (a byte-at-a-time loop mispredicted on
/// every float), and the digits move as fixed-size blocks from a padded copy of the text
/// ([`Padded`]): copies of the exact length were calls to `memcpy` of a few bytes each.
fn to_scientific(text: &[u8], out: &mut Scratch) -> usize {
    let (negative, t) = match text.split_first() {
        Some((b'-', rest)) => (true, rest),
        _ => (false, text),
    };
    let len = t.len().min(LONGEST);
    let mut padded = Padded([0; 2 * LONGEST]);
    // Two fixed-size copies that overlap (a copy of `len` bytes would be a call).
    match len {
        16.. => {
            padded.0[..16].copy_from_slice(&t[..16]);
            padded.0[len - 8..len].copy_from_slice(&t[len - 8..len]);
        }
        8.. => {
            padded.0[..8].copy_from_slice(&t[..8]);
            padded.0[len - 8..len].copy_from_slice(&t[len - 8..len]);
        }
        _ => {
            for (p, &c) in padded.0.iter_mut().zip(&t[..len]) {
                *p = c;
            }
        }
    }
    let t = &padded.0;
    out[1] = b'-';
    let mut n = 1 + usize::from(negative);
    // zmij's exponent is `e` and a sign before one to three digits.
    let e_at = (3..=5)
        .map(|k| len.wrapping_sub(k))
        .find(|&i| t.get(i) == Some(&b'e'));
    let power = if let Some(e) = e_at {
        // `d[.ddd]e±XX`: the mantissa as it is, the exponent without `+` or leading 0s.
        n = padded.put(out, n, 0, e);
        parse_exponent(&t[e + 1..len])
    } else if t[0] == b'0' {
        // `0.000ddd`: the digits after the zeros.
        let first = t[2..len]
            .iter()
            .position(|&c| c != b'0')
            .map_or(len, |i| i + 2);
        out[n] = if first < len { t[first] } else { b'0' };
        n += 1;
        if first + 1 < len {
            out[n] = b'.';
            n = padded.put(out, n + 1, first + 1, len);
        }
        1 - first as i32
    } else {
        // `ddd.ddd`: the first digit, then the rest of both parts (no `.0`).
        let point = t[..len].iter().position(|&c| c == b'.').unwrap_or(len);
        let end = if len == point + 2 && t[point + 1] == b'0' {
            point
        } else {
            len
        };
        out[n] = t[0];
        n += 1;
        if end > 1 {
            out[n] = b'.';
            n = padded.put(out, n + 1, 1, point);
            if end > point {
                n = padded.put(out, n, point + 1, end);
            }
        }
        point as i32 - 1
    };
    out[n] = b'e';
    out[n + 1] = b'-';
    n += 1 + usize::from(power < 0);
    let p = power.unsigned_abs();
    out[n] = b'0' + (p / 100) as u8;
    n += usize::from(p >= 100);
    out[n] = b'0' + (p / 10 % 10) as u8;
    n += usize::from(p >= 10);
    out[n] = b'0' + (p % 10) as u8;
    n + 1
}

/// The text of one field, with room for a whole [`Padded::put`] block past its end.
type Scratch = [u8; SCRATCH];

/// The bytes of [`Scratch`].
const SCRATCH: usize = 1 + 2 * LONGEST;

/// zmij's text (≤ [`LONGEST`] bytes) followed by zeros, so that any part of it can be moved
/// as one block of [`LONGEST`] bytes.
struct Padded([u8; 2 * LONGEST]);

impl Padded {
    /// Puts the text's bytes `from..to` at `out[at..]` and returns the end; the block's bytes
    /// past it are overwritten next or not written out.
    fn put(&self, out: &mut Scratch, at: usize, from: usize, to: usize) -> usize {
        let at = at.min(LONGEST + 1);
        let from = from.min(LONGEST);
        out[at..at + LONGEST].copy_from_slice(&self.0[from..from + LONGEST]);
        at + to.saturating_sub(from)
    }
}

fn parse_exponent(text: &[u8]) -> i32 {
    let (sign, digits) = match text.split_first() {
        Some((b'-', rest)) => (-1, rest),
        Some((b'+', rest)) => (1, rest),
        _ => (1, text),
    };
    sign * digits
        .iter()
        .fold(0i32, |v, &c| v * 10 + i32::from(c - b'0'))
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    fn ours(x: f64) -> String {
        let mut line = TextLine::new();
        line.push_float(b',', x);
        let text = String::from_utf8(line.as_bytes().to_vec()).expect("ASCII");
        let float = text.strip_prefix(',').expect("the separator first");
        float.to_string()
    }

    /// Compares with `core::fmt` and says which value differs (the whole point is identity).
    fn check(x: f64) {
        assert_eq!(ours(x), format!("{x:e}"), "bits {:#018x}", x.to_bits());
    }

    #[test]
    fn the_cases_that_differ_in_zmij_take_core_fmt() {
        for x in [
            -784726732281221.3,
            0.0,
            -0.0,
            1.0,
            0.5,
            123.25,
            1e16,
            f64::MAX,
            f64::MIN_POSITIVE,
            5e-324,
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
        ] {
            check(x);
        }
        assert!(!fast_is_exact(-784726732281221.3));
        assert!(fast_is_exact(0.1), "0.1 takes the fast path");
    }

    /// The product's magnitudes (quaternion components, sigmas in rad and rad/s, biases,
    /// scale factors) and uniformly random bit patterns over the whole range, subnormals and
    /// the exponents around the −26 limit included: identical text on 3·10⁶ values.
    #[test]
    fn identical_to_core_fmt_on_millions_of_values() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(20261217);
        let mut fast = 0;
        for k in 0..3_000_000u32 {
            let x = match k % 6 {
                0 => rng.random::<f64>() * 2.0 - 1.0,
                1 => rng.random::<f64>() * 4.8e-6,
                2 => (rng.random::<f64>() - 0.5) * 1e-9,
                3 => f64::from_bits(rng.random::<u64>()),
                // Exponents around the limit: integers of 13 … 53 bits scaled by 2^-20 … 2^-34
                // (ties and short bounds among them).
                4 => {
                    let m = rng.random::<u64>() >> (11 + k % 41);
                    m as f64 * (-f64::from(20 + k % 15)).exp2()
                }
                _ => f64::from_bits(rng.random::<u64>() & 0x000f_ffff_ffff_ffff),
            };
            fast += usize::from(fast_is_exact(x));
            check(x);
        }
        assert!(fast > 2_000_000, "{fast} of 3e6 on the fast path");
    }
}
