//! libdc1394's error codes as Rust types, and the driver's own errors.

use std::fmt;
use std::io;

use crate::ladybug::Mode;

macro_rules! error_codes {
    ($( $variant:ident = $value:literal, $cname:literal, $doc:literal; )*) => {
        /// Every `dc1394error_t` code of libdc1394 2.2 except `DC1394_SUCCESS`, plus codes a
        /// newer library might add.
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        pub enum ErrorCode {
            $( #[doc = $doc] $variant, )*
            /// A code this binding does not know (a newer libdc1394).
            Unknown(i32),
        }

        impl ErrorCode {
            /// Every known code, from -1 down to -39.
            pub const ALL: [ErrorCode; 39] = [$( ErrorCode::$variant, )*];

            /// The code for a raw `dc1394error_t`; `None` for 0 (`DC1394_SUCCESS`).
            pub const fn from_raw(raw: i32) -> Option<ErrorCode> {
                match raw {
                    0 => None,
                    $( $value => Some(ErrorCode::$variant), )*
                    other => Some(ErrorCode::Unknown(other)),
                }
            }

            /// The raw `dc1394error_t` value.
            pub const fn raw(self) -> i32 {
                match self {
                    $( ErrorCode::$variant => $value, )*
                    ErrorCode::Unknown(v) => v,
                }
            }

            /// The C enumerator's name (`"DC1394_RAW1394_FAILURE"`).
            pub const fn name(self) -> &'static str {
                match self {
                    $( ErrorCode::$variant => $cname, )*
                    ErrorCode::Unknown(_) => "unknown dc1394error_t",
                }
            }
        }
    };
}

error_codes! {
    Failure = -1, "DC1394_FAILURE", "Generic failure.";
    NotACamera = -2, "DC1394_NOT_A_CAMERA", "The node is not a camera.";
    FunctionNotSupported = -3, "DC1394_FUNCTION_NOT_SUPPORTED", "The camera does not support the function.";
    CameraNotInitialized = -4, "DC1394_CAMERA_NOT_INITIALIZED", "The camera is not initialised.";
    MemoryAllocationFailure = -5, "DC1394_MEMORY_ALLOCATION_FAILURE", "Memory allocation failed.";
    TaggedRegisterNotFound = -6, "DC1394_TAGGED_REGISTER_NOT_FOUND", "A tagged register is missing.";
    NoIsoChannel = -7, "DC1394_NO_ISO_CHANNEL", "No isochronous channel could be allocated.";
    NoBandwidth = -8, "DC1394_NO_BANDWIDTH", "No bus bandwidth could be allocated.";
    IoctlFailure = -9, "DC1394_IOCTL_FAILURE", "A kernel ioctl failed.";
    CaptureIsNotSet = -10, "DC1394_CAPTURE_IS_NOT_SET", "Capture is not set up.";
    CaptureIsRunning = -11, "DC1394_CAPTURE_IS_RUNNING", "Capture is already running.";
    Raw1394Failure = -12, "DC1394_RAW1394_FAILURE", "The raw1394/firewire-cdev layer failed.";
    Format7ErrorFlag1 = -13, "DC1394_FORMAT7_ERROR_FLAG_1", "The camera set Format_7 error flag 1 (bad settings).";
    Format7ErrorFlag2 = -14, "DC1394_FORMAT7_ERROR_FLAG_2", "The camera set Format_7 error flag 2 (bad packet size).";
    InvalidArgumentValue = -15, "DC1394_INVALID_ARGUMENT_VALUE", "An argument is invalid.";
    ReqValueOutsideRange = -16, "DC1394_REQ_VALUE_OUTSIDE_RANGE", "A requested value is out of range.";
    InvalidFeature = -17, "DC1394_INVALID_FEATURE", "Invalid feature.";
    InvalidVideoFormat = -18, "DC1394_INVALID_VIDEO_FORMAT", "Invalid video format.";
    InvalidVideoMode = -19, "DC1394_INVALID_VIDEO_MODE", "Invalid video mode.";
    InvalidFramerate = -20, "DC1394_INVALID_FRAMERATE", "Invalid frame rate.";
    InvalidTriggerMode = -21, "DC1394_INVALID_TRIGGER_MODE", "Invalid trigger mode.";
    InvalidTriggerSource = -22, "DC1394_INVALID_TRIGGER_SOURCE", "Invalid trigger source.";
    InvalidIsoSpeed = -23, "DC1394_INVALID_ISO_SPEED", "Invalid isochronous speed.";
    InvalidIidcVersion = -24, "DC1394_INVALID_IIDC_VERSION", "Invalid IIDC version.";
    InvalidColorCoding = -25, "DC1394_INVALID_COLOR_CODING", "Invalid Format_7 colour coding.";
    InvalidColorFilter = -26, "DC1394_INVALID_COLOR_FILTER", "Invalid Bayer tile.";
    InvalidCapturePolicy = -27, "DC1394_INVALID_CAPTURE_POLICY", "Invalid capture policy.";
    InvalidErrorCode = -28, "DC1394_INVALID_ERROR_CODE", "Invalid error code.";
    InvalidBayerMethod = -29, "DC1394_INVALID_BAYER_METHOD", "Invalid Bayer method.";
    InvalidVideo1394Device = -30, "DC1394_INVALID_VIDEO1394_DEVICE", "Invalid video1394 device.";
    InvalidOperationMode = -31, "DC1394_INVALID_OPERATION_MODE", "Invalid operation mode.";
    InvalidTriggerPolarity = -32, "DC1394_INVALID_TRIGGER_POLARITY", "Invalid trigger polarity.";
    InvalidFeatureMode = -33, "DC1394_INVALID_FEATURE_MODE", "Invalid feature mode.";
    InvalidLogType = -34, "DC1394_INVALID_LOG_TYPE", "Invalid log type.";
    InvalidByteOrder = -35, "DC1394_INVALID_BYTE_ORDER", "Invalid byte order.";
    InvalidStereoMethod = -36, "DC1394_INVALID_STEREO_METHOD", "Invalid stereo method.";
    BaslerNoMoreSffChunks = -37, "DC1394_BASLER_NO_MORE_SFF_CHUNKS", "Basler: no more SFF chunks.";
    BaslerCorruptedSffChunk = -38, "DC1394_BASLER_CORRUPTED_SFF_CHUNK", "Basler: corrupted SFF chunk.";
    BaslerUnknownSffChunk = -39, "DC1394_BASLER_UNKNOWN_SFF_CHUNK", "Basler: unknown SFF chunk.";
}

impl fmt::Display for ErrorCode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} ({})", self.name(), self.raw())
    }
}

/// An error of the live Ladybug3 driver.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// A libdc1394 call returned an error code; `message` is `dc1394_error_get_string`'s.
    #[error("{op}: {message} [{code}]")]
    Call {
        /// The libdc1394 function (and what it was asked to do).
        op: String,
        /// The typed code.
        code: ErrorCode,
        /// libdc1394's description of the code.
        message: String,
    },
    /// No IEEE-1394 stack could be opened (`dc1394_new` returned NULL).
    #[error("no IEEE-1394 camera found: no IEEE-1394 bus ({reason})")]
    NoBus {
        /// What is missing, as far as can be told.
        reason: String,
    },
    /// The bus was enumerated and holds no camera.
    #[error("no IEEE-1394 camera found: {reason}")]
    NoCamera {
        /// Why, as far as can be told.
        reason: String,
    },
    /// The camera asked for by GUID is not on the bus.
    #[error("camera {guid:#018x} is not on the IEEE-1394 bus (present: {present})")]
    CameraNotFound {
        /// The GUID asked for.
        guid: u64,
        /// The GUIDs present.
        present: String,
    },
    /// Cameras are present, but no Ladybug3 among them.
    #[error("no Ladybug3 on the IEEE-1394 bus (found: {found})")]
    NoLadybug {
        /// The models found.
        found: String,
    },
    /// More than one Ladybug3, and no GUID to choose.
    #[error("{count} Ladybug3 cameras on the bus ({guids}): set camera.guid to pick one")]
    SeveralLadybugs {
        /// How many.
        count: usize,
        /// Their GUIDs.
        guids: String,
    },
    /// `dc1394_camera_new` returned NULL.
    #[error(
        "could not open camera {guid:#018x} (dc1394_camera_new failed: permissions on \
         /dev/fw*, or another program holds the camera?)"
    )]
    OpenFailed {
        /// The camera.
        guid: u64,
    },
    /// The camera does not offer a video mode truthcart needs.
    #[error("camera {guid:#018x} does not offer {mode} (offers: {offered})")]
    ModeNotSupported {
        /// The camera.
        guid: u64,
        /// The mode asked for.
        mode: Mode,
        /// The Format7 modes it offers.
        offered: String,
    },
    /// A setting out of range, refused before touching the camera.
    #[error("invalid camera setting {name} = {value}: {reason}")]
    InvalidSetting {
        /// The setting.
        name: &'static str,
        /// Its value.
        value: String,
        /// The valid range.
        reason: String,
    },
    /// No frame arrived within the timeout.
    #[error("no frame from the camera within {timeout_ms} ms (transmission stalled or cable unplugged?)")]
    Timeout {
        /// The timeout.
        timeout_ms: u64,
    },
    /// Polling the capture file descriptor failed or reported the device gone.
    #[error("waiting for a frame on the capture fd: {0}")]
    Poll(#[source] io::Error),
    /// This build of truthcart has no libdc1394 (cargo feature `dc1394` off).
    #[error("built without libdc1394 support: rebuild hal with the `dc1394` feature (libdc1394-dev installed)")]
    Unsupported,
}

impl Error {
    /// True for errors after which the same capture may simply be retried (a timeout).
    pub fn is_timeout(&self) -> bool {
        matches!(self, Error::Timeout { .. })
    }

    /// The libdc1394 code, for call errors.
    pub fn code(&self) -> Option<ErrorCode> {
        match self {
            Error::Call { code, .. } => Some(*code),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn codes_round_trip() {
        assert_eq!(ErrorCode::from_raw(0), None);
        for (i, code) in ErrorCode::ALL.iter().enumerate() {
            assert_eq!(code.raw(), -(i as i32) - 1);
            assert_eq!(ErrorCode::from_raw(code.raw()), Some(*code));
            assert!(code.name().starts_with("DC1394_"));
        }
        assert_eq!(ErrorCode::from_raw(-12), Some(ErrorCode::Raw1394Failure));
        assert_eq!(ErrorCode::from_raw(-40), Some(ErrorCode::Unknown(-40)));
        assert_eq!(ErrorCode::Unknown(-40).raw(), -40);
        assert_eq!(ErrorCode::from_raw(7), Some(ErrorCode::Unknown(7)));
        assert_eq!(
            ErrorCode::NoBandwidth.to_string(),
            "DC1394_NO_BANDWIDTH (-8)"
        );
    }
}
