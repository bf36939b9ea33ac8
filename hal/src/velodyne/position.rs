//! Velodyne position packets (UDP port 8308): the sensor clock, IMU words and the GPS's NMEA
//! `$GPRMC` sentence.
//!
//! A Velodyne with a GPS receiver wired to it forwards the receiver's `$GPRMC` sentence in a
//! 512-byte position packet, next to the sensor's own clock (microseconds past the top of the
//! hour, the same clock as the data packets' timestamps). The HDL-32E layout, which this module
//! reads, is:
//!
//! | offset | size | field |
//! |---|---|---|
//! | 0   | 14  | reserved |
//! | 14  | 24  | 3 x (gyro, temperature, accel X, accel Y): 16-bit little-endian words |
//! | 38  | 160 | reserved |
//! | 198 | 4   | timestamp, µs past the hour, little-endian |
//! | 202 | 4   | reserved |
//! | 206 | 72  | NMEA `$GPRMC` sentence, ASCII, NUL-padded |
//! | 278 | 234 | reserved |
//!
//! The timestamp and NMEA offsets are the ones velodyne-decoder reads for every model
//! (`data[0xC6..]`, `data[0xCE..]`), and the real HDL-32E capture in `hal/data/velodyne` confirms the
//! timestamp: each of its 16 position packets carries a clock value 1.3 to 2.5 ms after the
//! timestamp (bytes 1200..1204, first firing) of the data packet captured just before it, about
//! one data-packet period. That unit had no GPS attached: its NMEA field, IMU words and
//! reserved bytes are all zero. Its firmware also sends position packets with the data
//! packets' IPv4 header (total length 1234 for 540 bytes); the pcap reader copes. (The HDL-64E S2 sends no position packets; its GPS time
//! arrives in the data packets' status bytes.)

use std::fmt;

/// A byte range inside the packet.
type Field = std::ops::Range<usize>;

/// Length of a position packet's UDP payload.
pub const POSITION_PACKET_LEN: usize = 512;
/// Length of the NMEA sentence field.
pub const NMEA_FIELD_LEN: usize = 72;
/// UDP port a Velodyne sends position packets to (the data packets' is
/// [`DATA_PORT`](super::packet::DATA_PORT)).
pub const POSITION_PORT: u16 = 8308;

mod field {
    use super::Field;
    pub const RESERVED_HEAD: Field = 0..14;
    /// Three IMU sensor groups of four 16-bit words each.
    pub const IMU: Field = 14..38;
    pub const RESERVED_MID: Field = 38..198;
    pub const TIMESTAMP: Field = 198..202;
    pub const RESERVED_AFTER_TIMESTAMP: Field = 202..206;
    pub const NMEA: Field = 206..278;
    pub const RESERVED_TAIL: Field = 278..512;
}

/// Why a position packet could not be read or written.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PositionError {
    /// The payload is not 512 bytes (a data packet on the wrong port, or a cut datagram).
    #[error("a position packet is {POSITION_PACKET_LEN} bytes, this payload is {len}")]
    Length {
        /// The payload's length.
        len: usize,
    },
    /// The NMEA field holds a byte that is not printable ASCII.
    #[error("NMEA field byte {offset} is {byte:#04x}, not printable ASCII")]
    NmeaNotAscii {
        /// Offset inside the 72-byte field.
        offset: usize,
        /// The byte.
        byte: u8,
    },
    /// A sentence to write does not fit the 72-byte field.
    #[error("a {len}-byte NMEA sentence does not fit the {NMEA_FIELD_LEN}-byte field")]
    NmeaTooLong {
        /// The sentence's length.
        len: usize,
    },
    /// The NMEA field holds a sentence that is not a valid RMC sentence.
    #[error("bad NMEA sentence {sentence:?}: {source}")]
    Nmea {
        /// The sentence as found in the packet.
        sentence: String,
        /// What is wrong with it.
        #[source]
        source: NmeaError,
    },
}

/// The raw words of one of the three IMU sensor groups (gyro, temperature, two accelerometer
/// axes), as 12-bit two's-complement ADC counts sign-extended to `i16`.
///
/// No scale is applied. The HDL-32E manual gives roughly 0.0977 °/s, 0.1453 °C (+25 °C) and
/// 0.00122 g per count; those are not verified here, because the only real capture has all
/// IMU words zero.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ImuRaw {
    /// Gyro rate, counts.
    pub gyro: i16,
    /// Gyro temperature, counts.
    pub temperature: i16,
    /// Acceleration along the group's X axis, counts.
    pub accel_x: i16,
    /// Acceleration along the group's Y axis, counts.
    pub accel_y: i16,
}

/// Sign-extends the low 12 bits of a word: the upper 4 are not part of the value.
fn sign_extend_12(word: u16) -> i16 {
    // Reinterpreting the shifted word as signed is the sign extension.
    ((word << 4) as i16) >> 4
}

/// A read/write view of a 512-byte Velodyne position packet.
#[derive(Debug, Clone)]
pub struct PositionPacket<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> PositionPacket<T> {
    /// Wraps a buffer without checking it.
    pub const fn new_unchecked(buffer: T) -> Self {
        PositionPacket { buffer }
    }

    /// Wraps a buffer and checks that it is exactly one position packet.
    pub fn new_checked(buffer: T) -> Result<Self, PositionError> {
        let packet = Self::new_unchecked(buffer);
        packet.check_len()?;
        Ok(packet)
    }

    /// Ensures that no accessor method will panic if called. The length must be exactly 512:
    /// a 1206-byte data packet is long enough but is not a position packet.
    pub fn check_len(&self) -> Result<(), PositionError> {
        let len = self.buffer.as_ref().len();
        if len != POSITION_PACKET_LEN {
            return Err(PositionError::Length { len });
        }
        Ok(())
    }

    /// Gives back the wrapped buffer.
    pub fn into_inner(self) -> T {
        self.buffer
    }

    /// The sensor clock when the packet was sent: microseconds past the top of the hour
    /// (0..3_599_999_999), the same clock as the data packets' timestamps.
    pub fn timestamp_us(&self) -> u32 {
        let b = &self.buffer.as_ref()[field::TIMESTAMP];
        u32::from_le_bytes([b[0], b[1], b[2], b[3]])
    }

    /// The three IMU sensor groups.
    pub fn imu(&self) -> [ImuRaw; 3] {
        let words = &self.buffer.as_ref()[field::IMU];
        let word = |i: usize| {
            let at = 2 * i;
            sign_extend_12(u16::from_le_bytes([words[at], words[at + 1]]))
        };
        [0, 1, 2].map(|group| ImuRaw {
            gyro: word(4 * group),
            temperature: word(4 * group + 1),
            accel_x: word(4 * group + 2),
            accel_y: word(4 * group + 3),
        })
    }

    /// Whether every reserved byte is zero (as on the real HDL-32E; newer firmware puts
    /// board temperatures and PPS status in some of them).
    pub fn reserved_bytes_are_zero(&self) -> bool {
        let buf = self.buffer.as_ref();
        [
            field::RESERVED_HEAD,
            field::RESERVED_MID,
            field::RESERVED_AFTER_TIMESTAMP,
            field::RESERVED_TAIL,
        ]
        .into_iter()
        .all(|range| buf[range].iter().all(|&b| b == 0))
    }

    /// The whole 72-byte NMEA field, padding included.
    pub fn nmea_field(&self) -> &[u8] {
        &self.buffer.as_ref()[field::NMEA]
    }

    /// The NMEA sentence bytes, up to the first NUL (empty when no GPS is attached).
    pub fn nmea_bytes(&self) -> &[u8] {
        let nmea = self.nmea_field();
        let end = nmea.iter().position(|&b| b == 0).unwrap_or(nmea.len());
        &nmea[..end]
    }

    /// The NMEA sentence as text, or `None` when the field is empty.
    pub fn nmea_sentence(&self) -> Result<Option<&str>, PositionError> {
        let bytes = self.nmea_bytes();
        if bytes.is_empty() {
            return Ok(None);
        }
        if let Some(offset) = bytes
            .iter()
            .position(|&b| !(b.is_ascii_graphic() || b == b' ' || b == b'\r' || b == b'\n'))
        {
            return Err(PositionError::NmeaNotAscii {
                offset,
                byte: bytes[offset],
            });
        }
        // All bytes were just checked to be ASCII.
        Ok(std::str::from_utf8(bytes).ok())
    }

    /// The `$GPRMC` sentence parsed and its checksum verified, or `None` when the field is
    /// empty.
    pub fn gprmc(&self) -> Result<Option<Gprmc>, PositionError> {
        let Some(sentence) = self.nmea_sentence()? else {
            return Ok(None);
        };
        Gprmc::parse(sentence)
            .map(Some)
            .map_err(|source| PositionError::Nmea {
                sentence: sentence.to_owned(),
                source,
            })
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> PositionPacket<T> {
    /// Sets the timestamp (µs past the hour).
    pub fn set_timestamp_us(&mut self, value: u32) {
        self.buffer.as_mut()[field::TIMESTAMP].copy_from_slice(&value.to_le_bytes());
    }

    /// Sets the three IMU groups (only the low 12 bits of each value are kept).
    pub fn set_imu(&mut self, imu: [ImuRaw; 3]) {
        let words = &mut self.buffer.as_mut()[field::IMU];
        for (group, raw) in imu.iter().enumerate() {
            for (k, value) in [raw.gyro, raw.temperature, raw.accel_x, raw.accel_y]
                .into_iter()
                .enumerate()
            {
                let at = 2 * (4 * group + k);
                // Keeping the two's-complement bit pattern, 12 bits of it, is the encoding.
                let word = (value as u16) & 0x0fff;
                words[at..at + 2].copy_from_slice(&word.to_le_bytes());
            }
        }
    }

    /// Writes an NMEA sentence into the field, NUL-padding the rest.
    pub fn set_nmea(&mut self, sentence: &[u8]) -> Result<(), PositionError> {
        if sentence.len() > NMEA_FIELD_LEN {
            return Err(PositionError::NmeaTooLong {
                len: sentence.len(),
            });
        }
        let nmea = &mut self.buffer.as_mut()[field::NMEA];
        nmea.fill(0);
        nmea[..sentence.len()].copy_from_slice(sentence);
        Ok(())
    }

    /// Zeroes every reserved byte.
    pub fn clear_reserved(&mut self) {
        let buf = self.buffer.as_mut();
        for range in [
            field::RESERVED_HEAD,
            field::RESERVED_MID,
            field::RESERVED_AFTER_TIMESTAMP,
            field::RESERVED_TAIL,
        ] {
            buf[range].fill(0);
        }
    }
}

/// The owned meaning of a position packet.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct PositionRepr {
    /// Sensor clock, µs past the hour.
    pub timestamp_us: u32,
    /// Raw IMU words.
    pub imu: [ImuRaw; 3],
    /// The NMEA sentence (empty without a GPS), not parsed: see [`Gprmc::parse`].
    pub nmea: String,
}

impl PositionRepr {
    /// Reads a packet; fails only if the NMEA field is not ASCII.
    pub fn parse<T: AsRef<[u8]>>(packet: &PositionPacket<T>) -> Result<Self, PositionError> {
        Ok(PositionRepr {
            timestamp_us: packet.timestamp_us(),
            imu: packet.imu(),
            nmea: packet.nmea_sentence()?.unwrap_or_default().to_owned(),
        })
    }

    /// Length of the packet this emits.
    pub const fn buffer_len(&self) -> usize {
        POSITION_PACKET_LEN
    }

    /// Writes the packet, reserved bytes zeroed.
    pub fn emit<T: AsRef<[u8]> + AsMut<[u8]>>(
        &self,
        packet: &mut PositionPacket<T>,
    ) -> Result<(), PositionError> {
        packet.set_nmea(self.nmea.as_bytes())?;
        packet.clear_reserved();
        packet.set_timestamp_us(self.timestamp_us);
        packet.set_imu(self.imu);
        Ok(())
    }
}

// ---------------------------------------------------------------------------------------------
// NMEA $GPRMC
// ---------------------------------------------------------------------------------------------

/// What is wrong with an NMEA RMC sentence.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum NmeaError {
    /// Nothing but whitespace.
    #[error("empty sentence")]
    Empty,
    /// The sentence does not start with `$`.
    #[error("does not start with '$'")]
    NoStart,
    /// No `*hh` checksum at the end (NMEA 0183 requires it on RMC; a cut sentence lacks it).
    #[error("no '*hh' checksum at the end")]
    NoChecksum,
    /// The checksum is not two hex digits.
    #[error("checksum {digits:?} is not two hex digits")]
    BadChecksumDigits {
        /// What follows the `*`.
        digits: String,
    },
    /// The checksum does not match the sentence.
    #[error("checksum says {stated:02X}, the sentence XORs to {computed:02X}")]
    ChecksumMismatch {
        /// The checksum in the sentence.
        stated: u8,
        /// The XOR of the bytes between `$` and `*`.
        computed: u8,
    },
    /// A sentence of another type.
    #[error("a {address} sentence, not RMC")]
    NotRmc {
        /// The address field (e.g. `GPGGA`).
        address: String,
    },
    /// Fewer fields than an RMC sentence has (through the date).
    #[error("{found} comma-separated fields, an RMC sentence has at least {needed}")]
    TooFewFields {
        /// Fields found, address included.
        found: usize,
        /// Fields needed.
        needed: usize,
    },
    /// A field that does not hold what RMC puts there.
    #[error("field {field} is {value:?}")]
    BadField {
        /// The field's name.
        field: &'static str,
        /// Its text.
        value: String,
    },
}

/// RMC status: whether the receiver trusts its fix.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FixStatus {
    /// `A`: active, the position is valid.
    Valid,
    /// `V`: void, a navigation receiver warning (no fix yet, or lost).
    Warning,
}

/// UTC time of day from an NMEA sentence.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UtcTime {
    /// Hour, 0..=23.
    pub hour: u8,
    /// Minute, 0..=59.
    pub minute: u8,
    /// Second, 0..=60 (60 during a leap second).
    pub second: u8,
    /// Fraction of the second, in microseconds (digits beyond the sixth are dropped).
    pub microsecond: u32,
}

impl UtcTime {
    /// Microseconds since midnight.
    pub fn micros_of_day(&self) -> u64 {
        ((u64::from(self.hour) * 60 + u64::from(self.minute)) * 60 + u64::from(self.second))
            * 1_000_000
            + u64::from(self.microsecond)
    }

    /// Microseconds past the top of the hour: comparable with the sensor clock
    /// ([`PositionPacket::timestamp_us`]) once the sensor is PPS-synchronised.
    pub fn micros_past_hour(&self) -> u64 {
        (u64::from(self.minute) * 60 + u64::from(self.second)) * 1_000_000
            + u64::from(self.microsecond)
    }
}

/// A UTC date from an NMEA sentence.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UtcDate {
    /// Full year: RMC sends two digits, read as 1980..=2079 (GPS did not exist before 1980).
    pub year: u16,
    /// Month, 1..=12.
    pub month: u8,
    /// Day of month, 1..=31.
    pub day: u8,
}

/// A parsed NMEA RMC ("recommended minimum") sentence, as a GPS receiver sends it through the
/// Velodyne.
///
/// Fields a receiver leaves empty (everything but the status, before the first fix) are
/// `None`. Any talker is accepted (`$GPRMC`, `$GNRMC`, ...).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gprmc {
    /// UTC time of the fix.
    pub utc_time: Option<UtcTime>,
    /// Whether the fix is valid.
    pub status: FixStatus,
    /// Latitude in degrees, north positive.
    pub latitude_deg: Option<f64>,
    /// Longitude in degrees, east positive.
    pub longitude_deg: Option<f64>,
    /// Speed over ground in knots.
    pub speed_knots: Option<f64>,
    /// Course over ground in degrees from true north.
    pub course_deg: Option<f64>,
    /// UTC date of the fix.
    pub date: Option<UtcDate>,
    /// Magnetic variation in degrees, east positive.
    pub magnetic_variation_deg: Option<f64>,
    /// NMEA 2.3 mode indicator (`A` autonomous, `D` differential, `E` estimated, `N` not
    /// valid...), when sent.
    pub mode: Option<char>,
}

/// Index of the fields of an RMC sentence, address first.
mod rmc {
    pub const TIME: usize = 1;
    pub const STATUS: usize = 2;
    pub const LAT: usize = 3;
    pub const LAT_HEMISPHERE: usize = 4;
    pub const LON: usize = 5;
    pub const LON_HEMISPHERE: usize = 6;
    pub const SPEED: usize = 7;
    pub const COURSE: usize = 8;
    pub const DATE: usize = 9;
    pub const MAG_VAR: usize = 10;
    pub const MAG_VAR_DIRECTION: usize = 11;
    pub const MODE: usize = 12;
    /// Through the date: the magnetic variation and mode came later or are often left out.
    pub const MIN_FIELDS: usize = DATE + 1;
}

fn bad(field: &'static str, value: &str) -> NmeaError {
    NmeaError::BadField {
        field,
        value: value.to_owned(),
    }
}

fn digits(field: &'static str, text: &str) -> Result<u32, NmeaError> {
    if text.is_empty() || !text.bytes().all(|b| b.is_ascii_digit()) {
        return Err(bad(field, text));
    }
    text.parse().map_err(|_| bad(field, text))
}

fn optional_number(field: &'static str, text: &str) -> Result<Option<f64>, NmeaError> {
    if text.is_empty() {
        return Ok(None);
    }
    let value: f64 = text.parse().map_err(|_| bad(field, text))?;
    if !value.is_finite() || value < 0.0 {
        return Err(bad(field, text));
    }
    Ok(Some(value))
}

fn parse_time(text: &str) -> Result<Option<UtcTime>, NmeaError> {
    if text.is_empty() {
        return Ok(None);
    }
    let (whole, fraction) = text.split_once('.').unwrap_or((text, ""));
    if whole.len() != 6 || !whole.is_ascii() {
        return Err(bad("UTC time", text));
    }
    let hour = digits("UTC time", &whole[0..2])?;
    let minute = digits("UTC time", &whole[2..4])?;
    let second = digits("UTC time", &whole[4..6])?;
    if hour > 23 || minute > 59 || second > 60 {
        return Err(bad("UTC time", text));
    }
    let microsecond = if fraction.is_empty() {
        0
    } else {
        if !fraction.bytes().all(|b| b.is_ascii_digit()) {
            return Err(bad("UTC time", text));
        }
        let kept = &fraction[..fraction.len().min(6)];
        // Pad to six digits: ".5" is 500000 µs.
        digits("UTC time", kept)? * 10u32.pow(6 - kept.len() as u32)
    };
    // All three were bounded above.
    Ok(Some(UtcTime {
        hour: hour as u8,
        minute: minute as u8,
        second: second as u8,
        microsecond,
    }))
}

fn parse_date(text: &str) -> Result<Option<UtcDate>, NmeaError> {
    if text.is_empty() {
        return Ok(None);
    }
    if text.len() != 6 || !text.is_ascii() {
        return Err(bad("date", text));
    }
    let day = digits("date", &text[0..2])?;
    let month = digits("date", &text[2..4])?;
    let yy = digits("date", &text[4..6])?;
    if !(1..=31).contains(&day) || !(1..=12).contains(&month) {
        return Err(bad("date", text));
    }
    let year = if yy < 80 { 2000 + yy } else { 1900 + yy };
    // Bounded above.
    Ok(Some(UtcDate {
        year: year as u16,
        month: month as u8,
        day: day as u8,
    }))
}

/// Reads `ddmm.mmmm` (latitude, `max_deg` 90) or `dddmm.mmmm` (longitude, 180) and its
/// hemisphere letter into signed degrees.
fn parse_angle(
    field: &'static str,
    text: &str,
    hemisphere: &str,
    positive: &str,
    negative: &str,
    max_deg: f64,
) -> Result<Option<f64>, NmeaError> {
    if text.is_empty() && hemisphere.is_empty() {
        return Ok(None);
    }
    let whole_len = text.find('.').unwrap_or(text.len());
    if whole_len < 3 || !text.is_ascii() {
        return Err(bad(field, text));
    }
    let degrees = f64::from(digits(field, &text[..whole_len - 2])?);
    let minutes: f64 = text[whole_len - 2..]
        .parse()
        .map_err(|_| bad(field, text))?;
    if !(0.0..60.0).contains(&minutes) {
        return Err(bad(field, text));
    }
    let magnitude = degrees + minutes / 60.0;
    if magnitude > max_deg {
        return Err(bad(field, text));
    }
    let sign = if hemisphere == positive {
        1.0
    } else if hemisphere == negative {
        -1.0
    } else {
        return Err(bad(field, hemisphere));
    };
    Ok(Some(sign * magnitude))
}

/// The NMEA checksum: XOR of every byte between `$` and `*`.
fn nmea_checksum(body: &str) -> u8 {
    body.bytes().fold(0, |acc, b| acc ^ b)
}

impl Gprmc {
    /// Parses an RMC sentence (`$GPRMC,...*hh`, trailing CR/LF allowed) and verifies its
    /// checksum.
    pub fn parse(sentence: &str) -> Result<Gprmc, NmeaError> {
        let sentence = sentence.trim_end_matches(['\r', '\n', ' ', '\0']);
        if sentence.trim().is_empty() {
            return Err(NmeaError::Empty);
        }
        let Some(after_dollar) = sentence.strip_prefix('$') else {
            return Err(NmeaError::NoStart);
        };
        let Some((body, stated)) = after_dollar.rsplit_once('*') else {
            return Err(NmeaError::NoChecksum);
        };
        if stated.len() != 2 || !stated.bytes().all(|b| b.is_ascii_hexdigit()) {
            return Err(NmeaError::BadChecksumDigits {
                digits: stated.to_owned(),
            });
        }
        let stated = u8::from_str_radix(stated, 16).map_err(|_| NmeaError::BadChecksumDigits {
            digits: stated.to_owned(),
        })?;
        let computed = nmea_checksum(body);
        if stated != computed {
            return Err(NmeaError::ChecksumMismatch { stated, computed });
        }

        let fields: Vec<&str> = body.split(',').collect();
        let address = fields.first().copied().unwrap_or_default();
        if address.len() != 5 || !address.ends_with("RMC") {
            return Err(NmeaError::NotRmc {
                address: address.to_owned(),
            });
        }
        if fields.len() < rmc::MIN_FIELDS {
            return Err(NmeaError::TooFewFields {
                found: fields.len(),
                needed: rmc::MIN_FIELDS,
            });
        }
        let get = |i: usize| fields.get(i).copied().unwrap_or_default();

        let status = match get(rmc::STATUS) {
            "A" => FixStatus::Valid,
            "V" => FixStatus::Warning,
            other => return Err(bad("status", other)),
        };
        let magnetic_variation_deg = match optional_number("magnetic variation", get(rmc::MAG_VAR))?
        {
            None => None,
            Some(v) => match get(rmc::MAG_VAR_DIRECTION) {
                "E" => Some(v),
                "W" => Some(-v),
                other => return Err(bad("magnetic variation direction", other)),
            },
        };
        let mode = match get(rmc::MODE) {
            "" => None,
            m if m.len() == 1 && m.bytes().all(|b| b.is_ascii_uppercase()) => m.chars().next(),
            other => return Err(bad("mode", other)),
        };
        Ok(Gprmc {
            utc_time: parse_time(get(rmc::TIME))?,
            status,
            latitude_deg: parse_angle(
                "latitude",
                get(rmc::LAT),
                get(rmc::LAT_HEMISPHERE),
                "N",
                "S",
                90.0,
            )?,
            longitude_deg: parse_angle(
                "longitude",
                get(rmc::LON),
                get(rmc::LON_HEMISPHERE),
                "E",
                "W",
                180.0,
            )?,
            speed_knots: optional_number("speed", get(rmc::SPEED))?,
            course_deg: optional_number("course", get(rmc::COURSE))?,
            date: parse_date(get(rmc::DATE))?,
            magnetic_variation_deg,
            mode,
        })
    }

    /// Formats the sentence as a Garmin GPS 18x (the receiver Velodyne documents) sends it:
    /// `$GPRMC,hhmmss,A,ddmm.mmmm,N,dddmm.mmmm,W,sss.s,ccc.c,ddmmyy,vvv.v,E,A*hh`, which is 72
    /// bytes and fills the packet's NMEA field exactly. Times with a fraction get two
    /// decimals. No CR/LF.
    pub fn to_sentence(&self) -> String {
        let mut body = String::from("GPRMC,");
        if let Some(t) = self.utc_time {
            body.push_str(&format!("{:02}{:02}{:02}", t.hour, t.minute, t.second));
            if t.microsecond != 0 {
                body.push_str(&format!(".{:02}", t.microsecond / 10_000));
            }
        }
        body.push(',');
        body.push(match self.status {
            FixStatus::Valid => 'A',
            FixStatus::Warning => 'V',
        });
        body.push(',');
        push_angle(&mut body, self.latitude_deg, 2, 'N', 'S');
        body.push(',');
        push_angle(&mut body, self.longitude_deg, 3, 'E', 'W');
        body.push(',');
        if let Some(v) = self.speed_knots {
            body.push_str(&format!("{v:05.1}"));
        }
        body.push(',');
        if let Some(v) = self.course_deg {
            body.push_str(&format!("{v:05.1}"));
        }
        body.push(',');
        if let Some(d) = self.date {
            body.push_str(&format!("{:02}{:02}{:02}", d.day, d.month, d.year % 100));
        }
        body.push(',');
        if let Some(v) = self.magnetic_variation_deg {
            body.push_str(&format!(
                "{:05.1},{}",
                v.abs(),
                if v < 0.0 { 'W' } else { 'E' }
            ));
        } else {
            body.push(',');
        }
        if let Some(m) = self.mode {
            body.push(',');
            body.push(m);
        }
        format!("${body}*{:02X}", nmea_checksum(&body))
    }
}

fn push_angle(out: &mut String, deg: Option<f64>, deg_digits: usize, pos: char, neg: char) {
    let Some(deg) = deg else {
        out.push(',');
        return;
    };
    let magnitude = deg.abs();
    // Work in 1e-4 minutes so that rounding never produces "60.0000" minutes.
    let total = (magnitude * 60.0 * 10_000.0).round() as u64;
    let (whole_deg, ten_thousandths) = (total / 600_000, total % 600_000);
    out.push_str(&format!(
        "{whole_deg:0deg_digits$}{:02}.{:04},{}",
        ten_thousandths / 10_000,
        ten_thousandths % 10_000,
        if deg < 0.0 { neg } else { pos }
    ));
}

impl fmt::Display for Gprmc {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&self.to_sentence())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pcap::PcapFile;
    use crate::velodyne::DATA_PORT;
    use std::path::PathBuf;

    fn real_capture() -> PathBuf {
        PathBuf::from(crate::test_files::HDL32E_PCAP)
    }

    /// A sentence in the Garmin 18x LVC format Velodyne documents for its GPS input.
    const GARMIN: &str = "$GPRMC,214844,A,3722.7813,N,12155.1238,W,000.0,000.0,051114,014.5,E,A*05";

    #[test]
    fn the_garmin_sentence_parses_and_round_trips() {
        // Make sure the test data itself is right first.
        let body = &GARMIN[1..GARMIN.len() - 3];
        assert_eq!(
            format!("{:02X}", nmea_checksum(body)),
            &GARMIN[GARMIN.len() - 2..]
        );
        assert_eq!(GARMIN.len(), NMEA_FIELD_LEN);

        let rmc = Gprmc::parse(&format!("{GARMIN}\r\n")).unwrap();
        assert_eq!(
            rmc.utc_time,
            Some(UtcTime {
                hour: 21,
                minute: 48,
                second: 44,
                microsecond: 0
            })
        );
        assert_eq!(rmc.status, FixStatus::Valid);
        let lat = rmc.latitude_deg.unwrap();
        let lon = rmc.longitude_deg.unwrap();
        assert!((lat - (37.0 + 22.7813 / 60.0)).abs() < 1e-12, "{lat}");
        assert!((lon + (121.0 + 55.1238 / 60.0)).abs() < 1e-12, "{lon}");
        assert_eq!(rmc.speed_knots, Some(0.0));
        assert_eq!(rmc.course_deg, Some(0.0));
        assert_eq!(
            rmc.date,
            Some(UtcDate {
                year: 2014,
                month: 11,
                day: 5
            })
        );
        assert_eq!(rmc.magnetic_variation_deg, Some(14.5));
        assert_eq!(rmc.mode, Some('A'));
        assert_eq!(rmc.to_sentence(), GARMIN);
        assert_eq!(
            rmc.utc_time.unwrap().micros_past_hour(),
            (48 * 60 + 44) * 1_000_000
        );
    }

    #[test]
    fn a_receiver_without_fix_leaves_fields_empty() {
        let body = "GPRMC,,V,,,,,,,,,,N";
        let s = format!("${body}*{:02X}", nmea_checksum(body));
        let rmc = Gprmc::parse(&s).unwrap();
        assert_eq!(rmc.status, FixStatus::Warning);
        assert_eq!(rmc.utc_time, None);
        assert_eq!(rmc.latitude_deg, None);
        assert_eq!(rmc.date, None);
        assert_eq!(rmc.mode, Some('N'));
        assert_eq!(Gprmc::parse(&rmc.to_sentence()).unwrap(), rmc);
    }

    #[test]
    fn generated_sentences_parse_back() {
        let rmc = Gprmc {
            utc_time: Some(UtcTime {
                hour: 9,
                minute: 5,
                second: 7,
                microsecond: 250_000,
            }),
            status: FixStatus::Valid,
            latitude_deg: Some(-33.856_7),
            longitude_deg: Some(151.215_3),
            speed_knots: Some(3.2),
            course_deg: Some(271.5),
            date: Some(UtcDate {
                year: 2024,
                month: 2,
                day: 29,
            }),
            magnetic_variation_deg: Some(-12.3),
            mode: None,
        };
        let parsed = Gprmc::parse(&rmc.to_sentence()).unwrap();
        assert_eq!(parsed.utc_time, rmc.utc_time);
        assert!((parsed.latitude_deg.unwrap() - rmc.latitude_deg.unwrap()).abs() < 2e-6);
        assert!((parsed.longitude_deg.unwrap() - rmc.longitude_deg.unwrap()).abs() < 2e-6);
        assert_eq!(parsed.magnetic_variation_deg, Some(-12.3));
        assert_eq!(parsed.date, rmc.date);
    }

    #[test]
    fn malformed_sentences_are_typed_errors() {
        let with_sum = |body: &str| format!("${body}*{:02X}", nmea_checksum(body));
        assert_eq!(Gprmc::parse("   "), Err(NmeaError::Empty));
        assert_eq!(Gprmc::parse("GPRMC,1*00"), Err(NmeaError::NoStart));
        // Cut in the middle, as a too-long sentence in a 72-byte field would be.
        assert_eq!(Gprmc::parse(&GARMIN[..60]), Err(NmeaError::NoChecksum));
        assert!(matches!(
            Gprmc::parse(&GARMIN.replace("*05", "*0G")),
            Err(NmeaError::BadChecksumDigits { .. })
        ));
        assert_eq!(
            Gprmc::parse(&GARMIN.replace("3722", "3723")),
            Err(NmeaError::ChecksumMismatch {
                stated: 0x05,
                computed: 0x04
            })
        );
        assert!(matches!(
            Gprmc::parse(&with_sum("GPGGA,214844,3722.7813,N")),
            Err(NmeaError::NotRmc { address }) if address == "GPGGA"
        ));
        assert!(matches!(
            Gprmc::parse(&with_sum("GPRMC,214844,A")),
            Err(NmeaError::TooFewFields { found: 3, .. })
        ));
        for (body, field) in [
            ("GPRMC,254844,A,,,,,,,,,", "UTC time"),
            ("GPRMC,214844,X,,,,,,,,,", "status"),
            ("GPRMC,214844,A,3799.0000,N,,,,,,,", "latitude"),
            ("GPRMC,214844,A,9100.0000,N,,,,,,,", "latitude"),
            ("GPRMC,214844,A,3722.7813,Q,,,,,,,", "latitude"),
            ("GPRMC,214844,A,,,18100.0000,E,,,,,", "longitude"),
            ("GPRMC,214844,A,,,,,-1.0,,,,", "speed"),
            ("GPRMC,214844,A,,,,,,,321399,,", "date"),
            (
                "GPRMC,214844,A,,,,,,,051114,1.0,X",
                "magnetic variation direction",
            ),
            ("GPRMC,214844,A,,,,,,,051114,,,AB", "mode"),
        ] {
            match Gprmc::parse(&with_sum(body)) {
                Err(NmeaError::BadField { field: f, .. }) => assert_eq!(f, field, "{body}"),
                other => panic!("{body}: {other:?}"),
            }
        }
    }

    #[test]
    fn packet_view_reads_what_the_repr_wrote() {
        let repr = PositionRepr {
            timestamp_us: 3_599_999_999,
            imu: [
                ImuRaw {
                    gyro: -2048,
                    temperature: 2047,
                    accel_x: -1,
                    accel_y: 0,
                },
                ImuRaw {
                    gyro: 100,
                    temperature: -100,
                    accel_x: 5,
                    accel_y: -5,
                },
                ImuRaw::default(),
            ],
            nmea: GARMIN.to_owned(),
        };
        let mut buf = [0xffu8; POSITION_PACKET_LEN];
        repr.emit(&mut PositionPacket::new_unchecked(&mut buf[..]))
            .unwrap();
        let packet = PositionPacket::new_checked(&buf[..]).unwrap();
        assert!(packet.reserved_bytes_are_zero());
        assert_eq!(buf[198..202], 3_599_999_999u32.to_le_bytes());
        assert_eq!(&buf[206..206 + 6], b"$GPRMC");
        assert_eq!(PositionRepr::parse(&packet).unwrap(), repr);
        let rmc = packet.gprmc().unwrap().unwrap();
        assert_eq!(rmc.to_sentence(), GARMIN);

        // Upper nibble garbage is not part of a 12-bit word.
        buf[14] = 0xff;
        buf[15] = 0xf7;
        let packet = PositionPacket::new_checked(&buf[..]).unwrap();
        assert_eq!(packet.imu()[0].gyro, 2047);
    }

    #[test]
    fn wrong_lengths_and_bad_nmea_bytes_are_errors() {
        assert_eq!(
            PositionPacket::new_checked(&[0u8; 1206][..]).unwrap_err(),
            PositionError::Length { len: 1206 }
        );
        assert!(PositionPacket::new_checked(&[0u8; 511][..]).is_err());
        let mut buf = [0u8; POSITION_PACKET_LEN];
        let mut packet = PositionPacket::new_unchecked(&mut buf[..]);
        assert_eq!(
            packet.set_nmea(&[b'x'; 73]),
            Err(PositionError::NmeaTooLong { len: 73 })
        );
        packet.set_nmea(b"$GPRMC,\x01").unwrap();
        assert_eq!(
            packet.nmea_sentence(),
            Err(PositionError::NmeaNotAscii { offset: 7, byte: 1 })
        );
        packet.set_nmea(b"$GPRMC,garbage*00").unwrap();
        let err = packet.gprmc().unwrap_err();
        assert!(err.to_string().contains("$GPRMC,garbage*00"), "{err}");
    }

    /// The 16 position packets of the real HDL-32E capture: a clock and nothing else (no GPS
    /// was attached, the IMU words are zero).
    #[test]
    fn real_hdl32e_position_packets() {
        let file = PcapFile::open(real_capture()).unwrap();
        // Every data packet's clock (bytes 1200..1204), in capture order.
        let data_clock: Vec<(u64, u32)> = file
            .datagrams(Some(DATA_PORT))
            .unwrap()
            .map(|d| {
                let b = &d.payload[1200..1204];
                (d.t_ns, u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            })
            .collect();
        assert_eq!(data_clock.len(), 84);

        let mut reader = file.datagrams(Some(POSITION_PORT)).unwrap();
        let mut previous = None;
        let mut n = 0;
        for datagram in &mut reader {
            n += 1;
            assert_eq!(datagram.src.port(), POSITION_PORT);
            let packet = PositionPacket::new_checked(datagram.payload).unwrap();
            let t_us = packet.timestamp_us();
            assert!(t_us < 3_600_000_000);
            if let Some(p) = previous {
                assert!(t_us > p, "position clock goes back: {p} then {t_us}");
            }
            previous = Some(t_us);
            // The sensor clock of the data packet captured just before this one.
            let before = data_clock
                .iter()
                .rev()
                .find(|(t_ns, _)| *t_ns <= datagram.t_ns)
                .map(|&(_, clock)| clock)
                .unwrap();
            // 1317..=2429 µs in this capture: about one data-packet period (1.33 ms here).
            let gap_us = i64::from(t_us) - i64::from(before);
            assert!(
                (1_000..3_000).contains(&gap_us),
                "position clock {t_us} vs data clock {before}"
            );
            assert_eq!(packet.imu(), [ImuRaw::default(); 3]);
            assert!(packet.reserved_bytes_are_zero());
            assert!(packet.nmea_field().iter().all(|&b| b == 0));
            assert_eq!(packet.gprmc(), Ok(None));
            assert_eq!(PositionRepr::parse(&packet).unwrap().nmea, "");
        }
        assert_eq!(n, 16);
        assert_eq!(reader.stats().udp_datagrams, 16);
        // 332.92 s to 333.03 s past the hour: 5 min 32.9 s.
        assert_eq!(previous, Some(333_027_242));
    }
}
