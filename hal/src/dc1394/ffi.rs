//! Hand-written bindings to the part of libdc1394 2.2 (Debian `libdc1394-dev` 2.2.6,
//! `<dc1394/dc1394.h>`) that the Ladybug3 driver uses.
//!
//! Why not a crate: the only one, libdc1394-sys 0.2.2, was generated on macOS and its tests
//! abort on current rustc; and bindgen at build time would drag libclang into every build of
//! `hal`. Thirty-odd functions are easier to check by eye, and the two structs whose fields
//! are read (`dc1394video_frame_t`, `dc1394camera_t`) are pinned below with compile-time
//! size and offset assertions against the 2.2.6 x86_64 layout (measured with `offsetof` on the
//! installed headers).
//!
//! C enums are passed as their 32-bit integer values: every libdc1394 enum here fits in an
//! `int`, and `dc1394error_t` is signed (0 = success, negative = error).

#![allow(non_camel_case_types, dead_code)]

use std::os::raw::{c_char, c_int, c_void};

/// `dc1394error_t`: 0 = success, negative = error code.
pub type dc1394error_t = i32;
/// `dc1394bool_t`.
pub type dc1394bool_t = u32;
/// `dc1394switch_t`.
pub type dc1394switch_t = u32;
/// `dc1394video_mode_t`.
pub type dc1394video_mode_t = u32;
/// `dc1394color_coding_t`.
pub type dc1394color_coding_t = u32;
/// `dc1394color_filter_t`.
pub type dc1394color_filter_t = u32;
/// `dc1394speed_t`.
pub type dc1394speed_t = u32;
/// `dc1394operation_mode_t`.
pub type dc1394operation_mode_t = u32;
/// `dc1394capture_policy_t`.
pub type dc1394capture_policy_t = u32;
/// `dc1394feature_t`.
pub type dc1394feature_t = u32;
/// `dc1394feature_mode_t`.
pub type dc1394feature_mode_t = u32;
/// `dc1394log_t`.
pub type dc1394log_t = u32;
/// `dc1394iidc_version_t`.
pub type dc1394iidc_version_t = u32;

pub const DC1394_SUCCESS: dc1394error_t = 0;
pub const DC1394_FALSE: dc1394bool_t = 0;
pub const DC1394_TRUE: dc1394bool_t = 1;
pub const DC1394_OFF: dc1394switch_t = 0;
pub const DC1394_ON: dc1394switch_t = 1;

pub const DC1394_VIDEO_MODE_MIN: dc1394video_mode_t = 64;
pub const DC1394_VIDEO_MODE_NUM: usize = 32;
pub const DC1394_VIDEO_MODE_FORMAT7_0: dc1394video_mode_t = 88;
pub const DC1394_VIDEO_MODE_FORMAT7_7: dc1394video_mode_t = 95;

pub const DC1394_COLOR_CODING_MONO8: dc1394color_coding_t = 352;
pub const DC1394_COLOR_CODING_RAW16: dc1394color_coding_t = 362;

pub const DC1394_OPERATION_MODE_LEGACY: dc1394operation_mode_t = 480;
pub const DC1394_OPERATION_MODE_1394B: dc1394operation_mode_t = 481;
pub const DC1394_ISO_SPEED_400: dc1394speed_t = 2;
pub const DC1394_ISO_SPEED_800: dc1394speed_t = 3;

pub const DC1394_CAPTURE_POLICY_WAIT: dc1394capture_policy_t = 672;
pub const DC1394_CAPTURE_POLICY_POLL: dc1394capture_policy_t = 673;
pub const DC1394_CAPTURE_FLAGS_DEFAULT: u32 = 0x0000_0004;

pub const DC1394_FEATURE_FRAME_RATE: dc1394feature_t = 431;
pub const DC1394_FEATURE_MODE_MANUAL: dc1394feature_mode_t = 736;

pub const DC1394_LOG_ERROR: dc1394log_t = 768;
pub const DC1394_LOG_WARNING: dc1394log_t = 769;
pub const DC1394_LOG_DEBUG: dc1394log_t = 770;

/// The library context (`dc1394_t`): opaque.
#[repr(C)]
pub struct dc1394_t {
    _opaque: [u8; 0],
}

/// `dc1394camera_id_t`.
#[repr(C)]
#[derive(Debug, Clone, Copy)]
pub struct dc1394camera_id_t {
    pub unit: u16,
    pub guid: u64,
}

/// `dc1394camera_list_t`.
#[repr(C)]
pub struct dc1394camera_list_t {
    pub num: u32,
    pub ids: *mut dc1394camera_id_t,
}

/// `dc1394camera_t` (2.2 layout). Read-only for us: libdc1394 owns and fills it.
#[repr(C)]
pub struct dc1394camera_t {
    pub guid: u64,
    pub unit: c_int,
    pub unit_spec_id: u32,
    pub unit_sw_version: u32,
    pub unit_sub_sw_version: u32,
    pub command_registers_base: u32,
    pub unit_directory: u32,
    pub unit_dependent_directory: u32,
    pub advanced_features_csr: u64,
    pub pio_control_csr: u64,
    pub sio_control_csr: u64,
    pub strobe_control_csr: u64,
    pub format7_csr: [u64; 8],
    pub iidc_version: dc1394iidc_version_t,
    pub vendor: *mut c_char,
    pub model: *mut c_char,
    pub vendor_id: u32,
    pub model_id: u32,
    pub bmode_capable: dc1394bool_t,
    pub one_shot_capable: dc1394bool_t,
    pub multi_shot_capable: dc1394bool_t,
    pub can_switch_on_off: dc1394bool_t,
    pub has_vmode_error_status: dc1394bool_t,
    pub has_feature_error_status: dc1394bool_t,
    pub max_mem_channel: c_int,
    pub flags: u32,
}

/// `dc1394video_frame_t` (2.2 names: `data_depth`, `packet_size`; older headers said
/// `bit_depth`, `bytes_per_packet`).
#[repr(C)]
pub struct dc1394video_frame_t {
    pub image: *mut u8,
    pub size: [u32; 2],
    pub position: [u32; 2],
    pub color_coding: dc1394color_coding_t,
    pub color_filter: dc1394color_filter_t,
    pub yuv_byte_order: u32,
    pub data_depth: u32,
    pub stride: u32,
    pub video_mode: dc1394video_mode_t,
    pub total_bytes: u64,
    pub image_bytes: u32,
    pub padding_bytes: u32,
    pub packet_size: u32,
    pub packets_per_frame: u32,
    /// Host wall-clock microseconds at the (estimated) start of the frame.
    pub timestamp: u64,
    /// Always 0 on the juju stack: count drops from the sequence id instead.
    pub frames_behind: u32,
    pub camera: *mut dc1394camera_t,
    pub id: u32,
    pub allocated_image_bytes: u64,
    pub little_endian: dc1394bool_t,
    pub data_in_padding: dc1394bool_t,
}

/// `dc1394video_modes_t`.
#[repr(C)]
pub struct dc1394video_modes_t {
    pub num: u32,
    pub modes: [dc1394video_mode_t; DC1394_VIDEO_MODE_NUM],
}

// The 2.2.6 x86_64 layout, measured with offsetof on the installed headers: a mismatch here
// would make every field read garbage, so it fails the build instead.
const _: () = {
    use std::mem::{align_of, offset_of, size_of};
    assert!(size_of::<dc1394video_frame_t>() == 120);
    assert!(align_of::<dc1394video_frame_t>() == 8);
    assert!(offset_of!(dc1394video_frame_t, image) == 0);
    assert!(offset_of!(dc1394video_frame_t, size) == 8);
    assert!(offset_of!(dc1394video_frame_t, position) == 16);
    assert!(offset_of!(dc1394video_frame_t, color_coding) == 24);
    assert!(offset_of!(dc1394video_frame_t, color_filter) == 28);
    assert!(offset_of!(dc1394video_frame_t, yuv_byte_order) == 32);
    assert!(offset_of!(dc1394video_frame_t, data_depth) == 36);
    assert!(offset_of!(dc1394video_frame_t, stride) == 40);
    assert!(offset_of!(dc1394video_frame_t, video_mode) == 44);
    assert!(offset_of!(dc1394video_frame_t, total_bytes) == 48);
    assert!(offset_of!(dc1394video_frame_t, image_bytes) == 56);
    assert!(offset_of!(dc1394video_frame_t, padding_bytes) == 60);
    assert!(offset_of!(dc1394video_frame_t, packet_size) == 64);
    assert!(offset_of!(dc1394video_frame_t, packets_per_frame) == 68);
    assert!(offset_of!(dc1394video_frame_t, timestamp) == 72);
    assert!(offset_of!(dc1394video_frame_t, frames_behind) == 80);
    assert!(offset_of!(dc1394video_frame_t, camera) == 88);
    assert!(offset_of!(dc1394video_frame_t, id) == 96);
    assert!(offset_of!(dc1394video_frame_t, allocated_image_bytes) == 104);
    assert!(offset_of!(dc1394video_frame_t, little_endian) == 112);
    assert!(offset_of!(dc1394video_frame_t, data_in_padding) == 116);

    assert!(size_of::<dc1394camera_t>() == 200);
    assert!(offset_of!(dc1394camera_t, unit) == 8);
    assert!(offset_of!(dc1394camera_t, advanced_features_csr) == 40);
    assert!(offset_of!(dc1394camera_t, format7_csr) == 72);
    assert!(offset_of!(dc1394camera_t, iidc_version) == 136);
    assert!(offset_of!(dc1394camera_t, vendor) == 144);
    assert!(offset_of!(dc1394camera_t, model) == 152);
    assert!(offset_of!(dc1394camera_t, vendor_id) == 160);
    assert!(offset_of!(dc1394camera_t, bmode_capable) == 168);
    assert!(offset_of!(dc1394camera_t, max_mem_channel) == 192);
    assert!(offset_of!(dc1394camera_t, flags) == 196);

    assert!(size_of::<dc1394camera_id_t>() == 16);
    assert!(size_of::<dc1394camera_list_t>() == 16);
    assert!(size_of::<dc1394video_modes_t>() == 132);
};

/// `void (*)(dc1394log_t type, const char *message, void *user)`.
pub type dc1394log_handler_t = extern "C" fn(dc1394log_t, *const c_char, *mut c_void);

#[link(name = "dc1394")]
extern "C" {
    pub fn dc1394_new() -> *mut dc1394_t;
    pub fn dc1394_free(dc1394: *mut dc1394_t);
    pub fn dc1394_camera_enumerate(
        dc1394: *mut dc1394_t,
        list: *mut *mut dc1394camera_list_t,
    ) -> dc1394error_t;
    pub fn dc1394_camera_free_list(list: *mut dc1394camera_list_t);
    pub fn dc1394_camera_new(dc1394: *mut dc1394_t, guid: u64) -> *mut dc1394camera_t;
    pub fn dc1394_camera_free(camera: *mut dc1394camera_t);

    pub fn dc1394_error_get_string(error: dc1394error_t) -> *const c_char;
    pub fn dc1394_log_register_handler(
        kind: dc1394log_t,
        handler: Option<dc1394log_handler_t>,
        user: *mut c_void,
    ) -> dc1394error_t;

    pub fn dc1394_video_get_supported_modes(
        camera: *mut dc1394camera_t,
        modes: *mut dc1394video_modes_t,
    ) -> dc1394error_t;
    pub fn dc1394_video_set_operation_mode(
        camera: *mut dc1394camera_t,
        mode: dc1394operation_mode_t,
    ) -> dc1394error_t;
    pub fn dc1394_video_get_operation_mode(
        camera: *mut dc1394camera_t,
        mode: *mut dc1394operation_mode_t,
    ) -> dc1394error_t;
    pub fn dc1394_video_set_iso_speed(
        camera: *mut dc1394camera_t,
        speed: dc1394speed_t,
    ) -> dc1394error_t;
    pub fn dc1394_video_get_iso_speed(
        camera: *mut dc1394camera_t,
        speed: *mut dc1394speed_t,
    ) -> dc1394error_t;
    pub fn dc1394_video_set_mode(
        camera: *mut dc1394camera_t,
        mode: dc1394video_mode_t,
    ) -> dc1394error_t;
    pub fn dc1394_video_get_mode(
        camera: *mut dc1394camera_t,
        mode: *mut dc1394video_mode_t,
    ) -> dc1394error_t;
    pub fn dc1394_video_set_transmission(
        camera: *mut dc1394camera_t,
        pwr: dc1394switch_t,
    ) -> dc1394error_t;

    pub fn dc1394_format7_get_max_image_size(
        camera: *mut dc1394camera_t,
        mode: dc1394video_mode_t,
        h_size: *mut u32,
        v_size: *mut u32,
    ) -> dc1394error_t;
    pub fn dc1394_format7_set_image_size(
        camera: *mut dc1394camera_t,
        mode: dc1394video_mode_t,
        width: u32,
        height: u32,
    ) -> dc1394error_t;
    pub fn dc1394_format7_set_image_position(
        camera: *mut dc1394camera_t,
        mode: dc1394video_mode_t,
        left: u32,
        top: u32,
    ) -> dc1394error_t;
    pub fn dc1394_format7_get_color_coding(
        camera: *mut dc1394camera_t,
        mode: dc1394video_mode_t,
        coding: *mut dc1394color_coding_t,
    ) -> dc1394error_t;
    pub fn dc1394_format7_get_recommended_packet_size(
        camera: *mut dc1394camera_t,
        mode: dc1394video_mode_t,
        packet_size: *mut u32,
    ) -> dc1394error_t;
    pub fn dc1394_format7_get_packet_parameters(
        camera: *mut dc1394camera_t,
        mode: dc1394video_mode_t,
        unit_bytes: *mut u32,
        max_bytes: *mut u32,
    ) -> dc1394error_t;
    pub fn dc1394_format7_set_packet_size(
        camera: *mut dc1394camera_t,
        mode: dc1394video_mode_t,
        packet_size: u32,
    ) -> dc1394error_t;
    pub fn dc1394_format7_get_total_bytes(
        camera: *mut dc1394camera_t,
        mode: dc1394video_mode_t,
        total_bytes: *mut u64,
    ) -> dc1394error_t;

    pub fn dc1394_get_control_registers(
        camera: *mut dc1394camera_t,
        offset: u64,
        value: *mut u32,
        num_regs: u32,
    ) -> dc1394error_t;
    pub fn dc1394_set_control_registers(
        camera: *mut dc1394camera_t,
        offset: u64,
        value: *const u32,
        num_regs: u32,
    ) -> dc1394error_t;

    pub fn dc1394_feature_set_power(
        camera: *mut dc1394camera_t,
        feature: dc1394feature_t,
        pwr: dc1394switch_t,
    ) -> dc1394error_t;
    pub fn dc1394_feature_set_mode(
        camera: *mut dc1394camera_t,
        feature: dc1394feature_t,
        mode: dc1394feature_mode_t,
    ) -> dc1394error_t;
    pub fn dc1394_feature_set_absolute_control(
        camera: *mut dc1394camera_t,
        feature: dc1394feature_t,
        pwr: dc1394switch_t,
    ) -> dc1394error_t;
    pub fn dc1394_feature_set_absolute_value(
        camera: *mut dc1394camera_t,
        feature: dc1394feature_t,
        value: f32,
    ) -> dc1394error_t;
    pub fn dc1394_feature_get_absolute_value(
        camera: *mut dc1394camera_t,
        feature: dc1394feature_t,
        value: *mut f32,
    ) -> dc1394error_t;

    pub fn dc1394_capture_setup(
        camera: *mut dc1394camera_t,
        num_dma_buffers: u32,
        flags: u32,
    ) -> dc1394error_t;
    pub fn dc1394_capture_stop(camera: *mut dc1394camera_t) -> dc1394error_t;
    pub fn dc1394_capture_get_fileno(camera: *mut dc1394camera_t) -> c_int;
    pub fn dc1394_capture_dequeue(
        camera: *mut dc1394camera_t,
        policy: dc1394capture_policy_t,
        frame: *mut *mut dc1394video_frame_t,
    ) -> dc1394error_t;
    pub fn dc1394_capture_enqueue(
        camera: *mut dc1394camera_t,
        frame: *mut dc1394video_frame_t,
    ) -> dc1394error_t;
    pub fn dc1394_capture_is_frame_corrupt(
        camera: *mut dc1394camera_t,
        frame: *mut dc1394video_frame_t,
    ) -> dc1394bool_t;

    pub fn dc1394_read_cycle_timer(
        camera: *mut dc1394camera_t,
        cycle_timer: *mut u32,
        local_time: *mut u64,
    ) -> dc1394error_t;
}
