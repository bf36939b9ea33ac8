//! The Internet checksum (RFC 1071): the ones' complement sum that the IPv4 header checksum
//! and the UDP checksum are both made of.

/// The ones' complement sum of 16-bit big-endian words (RFC 1071), not yet inverted.
pub(super) fn ones_complement_sum(mut acc: u32, data: &[u8]) -> u32 {
    let mut chunks = data.chunks_exact(2);
    for pair in &mut chunks {
        acc += u32::from(u16::from_be_bytes([pair[0], pair[1]]));
    }
    if let [last] = chunks.remainder() {
        acc += u32::from(*last) << 8;
    }
    acc
}

pub(super) fn fold_checksum(mut acc: u32) -> u16 {
    while acc > 0xffff {
        acc = (acc & 0xffff) + (acc >> 16);
    }
    // Truncation is the point: the fold above leaves 16 significant bits.
    !(acc as u16)
}
