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

/// Writes `x` as `format!("{x:e}")` would (see the module's note on why it is the same).
pub fn write_sci(out: &mut impl Write, x: f64) -> io::Result<()> {
    if !fast_is_exact(x) {
        return write!(out, "{x:e}");
    }
    let mut buffer = zmij::Buffer::new();
    let mut text = [0u8; LONGEST];
    let n = to_scientific(buffer.format_finite(x).as_bytes(), &mut text);
    out.write_all(&text[..n])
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
/// in `core::fmt`'s scientific form (`-1.23e-3`, `1.5e-7`, `1.225e1`, `1e16`) into `out`;
/// returns the length. zmij writes no trailing zeros but the `.0` of a whole number.
fn to_scientific(text: &[u8], out: &mut [u8; LONGEST]) -> usize {
    let mut n = 0;
    let text = match text.split_first() {
        Some((b'-', rest)) => {
            out[0] = b'-';
            n = 1;
            rest
        }
        _ => text,
    };
    let mut put = |bytes: &[u8]| {
        out[n..n + bytes.len()].copy_from_slice(bytes);
        n += bytes.len();
    };
    let power = if let Some(e) = text.iter().position(|&c| c == b'e') {
        // Already `d[.ddd]e±XX`: the mantissa as it is, the exponent without `+` or leading 0s.
        put(&text[..e]);
        parse_exponent(&text[e + 1..])
    } else {
        let point = text.iter().position(|&c| c == b'.').unwrap_or(text.len());
        let (whole, fraction) = (&text[..point], text.get(point + 1..).unwrap_or(&[]));
        let fraction = match fraction {
            [b'0'] => &[][..],
            f => f,
        };
        if whole == b"0" {
            // 0.000ddd: the digits after the zeros.
            let zeros = fraction.iter().take_while(|&&c| c == b'0').count();
            let (first, rest) = fraction[zeros..].split_first().unwrap_or((&b'0', &[]));
            put(std::slice::from_ref(first));
            if !rest.is_empty() {
                put(b".");
                put(rest);
            }
            -(zeros as i32) - 1
        } else {
            // ddd.ddd: the first digit, then the rest of both parts.
            let (first, rest) = whole.split_first().unwrap_or((&b'0', &[]));
            put(std::slice::from_ref(first));
            if !rest.is_empty() || !fraction.is_empty() {
                put(b".");
                put(rest);
                put(fraction);
            }
            whole.len() as i32 - 1
        }
    };
    put(b"e");
    if power < 0 {
        put(b"-");
    }
    let p = power.unsigned_abs();
    let digits = [
        b'0' + (p / 100) as u8,
        b'0' + (p / 10 % 10) as u8,
        b'0' + (p % 10) as u8,
    ];
    let skip = if p >= 100 {
        0
    } else if p >= 10 {
        1
    } else {
        2
    };
    put(&digits[skip..]);
    n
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
        let mut v = Vec::new();
        write_sci(&mut v, x).expect("write to a Vec");
        String::from_utf8(v).expect("ASCII")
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
