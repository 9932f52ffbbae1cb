//! CRC-16 of DYNAMIXEL Protocol 2.0: polynomial 0x8005 (x^16 + x^15 + x^2 + 1), initial value 0,
//! not reflected, no final xor ("CRC-16/BUYPASS"). Same table algorithm as the SDK's `updateCRC`.

/// Lookup table, generated at compile time (identical to the SDK's `crc_table`).
const TABLE: [u16; 256] = make_table();

const fn make_table() -> [u16; 256] {
    let mut table = [0u16; 256];
    let mut i = 0;
    while i < 256 {
        let mut crc = (i as u16) << 8;
        let mut bit = 0;
        while bit < 8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ 0x8005
            } else {
                crc << 1
            };
            bit += 1;
        }
        table[i] = crc;
        i += 1;
    }
    table
}

/// Continues a CRC over more bytes (`crc_accum` = 0 to start).
pub fn update(mut crc_accum: u16, bytes: &[u8]) -> u16 {
    for &b in bytes {
        let i = (((crc_accum >> 8) as u8) ^ b) as usize;
        crc_accum = (crc_accum << 8) ^ TABLE[i];
    }
    crc_accum
}

/// CRC of a whole byte slice.
pub fn crc16(bytes: &[u8]) -> u16 {
    update(0, bytes)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sdk_table_entries() {
        // First entries of the SDK's crc_table.
        assert_eq!(&TABLE[..4], &[0x0000, 0x8005, 0x800F, 0x000A]);
        assert_eq!(TABLE[255], 0x0202);
    }

    #[test]
    fn ping_vector() {
        // Ping to id 1: FF FF FD 00 01 03 00 01 | 19 4E
        assert_eq!(
            crc16(&[0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x03, 0x00, 0x01]),
            0x4E19
        );
    }

    #[test]
    fn check_value() {
        // CRC-16/BUYPASS check value.
        assert_eq!(crc16(b"123456789"), 0xFEE8);
    }

    #[test]
    fn incremental_equals_whole() {
        let data: Vec<u8> = (0..=255u8).collect();
        assert_eq!(update(update(0, &data[..100]), &data[100..]), crc16(&data));
    }
}
