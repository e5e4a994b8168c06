//! Small helpers every stage shares.

pub mod atomic;
pub mod components;
pub mod lock;

/// The bits of `x` as an unsigned integer that orders as [`f32::total_cmp`] does, so sort keys
/// built from floats compare as plain integers (the bins' depths, the cell list's x).
pub fn total_order_key(x: f32) -> u32 {
    let bits = x.to_bits();
    if bits >> 31 == 1 {
        !bits
    } else {
        bits | 0x8000_0000
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn total_order_key_orders_as_total_cmp() {
        let v =
            [f32::NEG_INFINITY, -3.5, -1e-30, -0.0, 0.0, 1e-38, 0.5, 2.0, f32::MAX, f32::INFINITY, f32::NAN, -f32::NAN];
        for a in v {
            for b in v {
                assert_eq!(total_order_key(a).cmp(&total_order_key(b)), a.total_cmp(&b), "{a} {b}");
            }
        }
    }
}
