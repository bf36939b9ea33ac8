//! Camera frames to images: decoding Ladybug3 frames (JPEG Bayer planes or raw mosaics) to
//! colour with OpenCV, encoding them back (tests, tools), and rectification with a sensor's
//! intrinsics. The acquisition hot path never comes here: it moves frames as bytes.

pub mod decode;
pub mod encode;
pub mod rectify;

pub use decode::{BayerPattern, DecodeError, DecodeParams, Decoder};
pub use rectify::{Intrinsics, Rectifier, RectifierCache};
