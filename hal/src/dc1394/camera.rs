//! A safe RAII wrapper over libdc1394: context, camera list, camera, capture, DMA frame.
//!
//! Ownership mirrors libdc1394's rules so that cleanup happens on every path, errors
//! included: a [`Camera`] keeps its [`Context`] alive (an `Arc`), a [`Capture`] owns its
//! camera and stops transmission and capture on drop, a [`DmaFrame`] borrows its capture and
//! gives its buffer back to the DMA ring (`dc1394_capture_enqueue`) on drop. The camera list
//! from enumeration never escapes a function and is freed by a guard.

use std::ffi::CStr;
use std::os::raw::{c_char, c_int, c_void};
use std::ptr::{self, NonNull};
use std::sync::{Arc, Mutex, MutexGuard, Once};
use std::time::{Duration, Instant};

use super::error::{Error, ErrorCode};
use super::fd::wait_readable;
use super::ffi;
use super::info::{
    frame_info_value, jpeg_ctrl_value, reg, CameraDescription, CameraId, CameraReport,
    Format7ModeInfo, Format7Setup, LadybugRegisters,
};
use super::settings::{CaptureSettings, JpegQuality};
use crate::ladybug::{CycleTime, Mode};

/// libdc1394's description of an error code (`dc1394_error_get_string`).
pub fn error_message(code: i32) -> String {
    // SAFETY: dc1394_error_get_string accepts any value and returns NULL for codes outside
    // its table, or a pointer to a static NUL-terminated string.
    let p = unsafe { ffi::dc1394_error_get_string(code) };
    if p.is_null() {
        return format!("unknown libdc1394 error {code}");
    }
    // SAFETY: non-NULL results point to static strings inside the library.
    unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned()
}

/// Turns a `dc1394error_t` into `Ok` or a typed [`Error::Call`] naming the operation.
pub fn check(op: &str, err: ffi::dc1394error_t) -> Result<(), Error> {
    match ErrorCode::from_raw(err) {
        None => Ok(()),
        Some(code) => Err(Error::Call {
            op: op.to_owned(),
            code,
            message: error_message(err),
        }),
    }
}

extern "C" fn log_handler(kind: ffi::dc1394log_t, message: *const c_char, _user: *mut c_void) {
    if message.is_null() {
        return;
    }
    // SAFETY: libdc1394 passes a NUL-terminated message valid for the duration of the call.
    let msg = unsafe { CStr::from_ptr(message) }.to_string_lossy();
    match kind {
        ffi::DC1394_LOG_ERROR => log::error!(target: "libdc1394", "{msg}"),
        ffi::DC1394_LOG_WARNING => log::warn!(target: "libdc1394", "{msg}"),
        _ => log::debug!(target: "libdc1394", "{msg}"),
    }
}

/// Routes libdc1394's own messages (by default printed to stderr) into the `log` crate, once
/// per process.
fn install_log_handler() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        for kind in [ffi::DC1394_LOG_ERROR, ffi::DC1394_LOG_WARNING] {
            // SAFETY: the handler is a plain extern "C" fn that lives for the whole program
            // and ignores the user pointer.
            let err = unsafe {
                ffi::dc1394_log_register_handler(kind, Some(log_handler), ptr::null_mut())
            };
            if let Err(e) = check("dc1394_log_register_handler", err) {
                log::debug!("{e}");
            }
        }
    });
}

struct ContextInner {
    raw: NonNull<ffi::dc1394_t>,
    /// Serialises every use of `raw`: libdc1394 documents no thread safety for its context.
    lock: Mutex<()>,
}

// SAFETY: `raw` is only handed to libdc1394 while `lock` is held, so no two threads use the
// context at once; libdc1394 keeps no state tied to the thread that created it.
unsafe impl Send for ContextInner {}
// SAFETY: camera valid; plain enum arguments. all access goes through `lock`.
unsafe impl Sync for ContextInner {}

impl ContextInner {
    fn lock(&self) -> MutexGuard<'_, ()> {
        // A panic while holding the lock leaves nothing half-done on our side.
        self.lock
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner())
    }
}

impl Drop for ContextInner {
    fn drop(&mut self) {
        // SAFETY: `raw` came from dc1394_new and is freed exactly once, here; every Camera
        // holds an Arc to this, so no camera outlives the context.
        unsafe { ffi::dc1394_free(self.raw.as_ptr()) }
    }
}

/// The libdc1394 library context (`dc1394_t`).
pub struct Context {
    inner: Arc<ContextInner>,
}

/// Frees a camera list on every path out of [`Context::enumerate`].
struct ListGuard(NonNull<ffi::dc1394camera_list_t>);

impl Drop for ListGuard {
    fn drop(&mut self) {
        // SAFETY: the list came from a successful dc1394_camera_enumerate and is freed once.
        unsafe { ffi::dc1394_camera_free_list(self.0.as_ptr()) }
    }
}

impl Context {
    /// Opens libdc1394. Fails with [`Error::NoBus`] when no IEEE-1394 stack can be opened
    /// (`dc1394_new` returns NULL: no juju `/dev/fw*`, no raw1394).
    pub fn new() -> Result<Context, Error> {
        install_log_handler();
        // SAFETY: dc1394_new has no preconditions; it returns NULL when no platform can be
        // initialised.
        let raw = unsafe { ffi::dc1394_new() };
        let raw = NonNull::new(raw).ok_or_else(|| Error::NoBus {
            reason: super::bus_diagnosis(),
        })?;
        Ok(Context {
            inner: Arc::new(ContextInner {
                raw,
                lock: Mutex::new(()),
            }),
        })
    }

    /// Lists the cameras on the bus (an empty list is success: a bus with no camera).
    pub fn enumerate(&self) -> Result<Vec<CameraId>, Error> {
        let _guard = self.inner.lock();
        let mut list: *mut ffi::dc1394camera_list_t = ptr::null_mut();
        // SAFETY: the context is valid while `self` lives and is locked; `list` is an
        // out-pointer that libdc1394 sets to a newly allocated list on success.
        let err = unsafe { ffi::dc1394_camera_enumerate(self.inner.raw.as_ptr(), &mut list) };
        // Free whatever was allocated even if the call failed half-way.
        let list = NonNull::new(list).map(ListGuard);
        check("dc1394_camera_enumerate", err)?;
        let Some(list) = list else {
            return Ok(Vec::new());
        };
        // SAFETY: the list stays valid until the guard frees it at the end of this function.
        let l = unsafe { list.0.as_ref() };
        if l.num == 0 || l.ids.is_null() {
            return Ok(Vec::new());
        }
        // SAFETY: `ids` points to `num` initialised entries owned by the list.
        let ids = unsafe { std::slice::from_raw_parts(l.ids, l.num as usize) };
        Ok(ids
            .iter()
            .map(|id| CameraId {
                guid: id.guid,
                unit: id.unit,
            })
            .collect())
    }

    fn open_raw(&self, guid: u64) -> Result<Camera, Error> {
        let _guard = self.inner.lock();
        // SAFETY: the context is valid and locked; dc1394_camera_new returns NULL on failure.
        let raw = unsafe { ffi::dc1394_camera_new(self.inner.raw.as_ptr(), guid) };
        let raw = NonNull::new(raw).ok_or(Error::OpenFailed { guid })?;
        Ok(Camera {
            raw,
            _context: Arc::clone(&self.inner),
        })
    }

    fn no_camera() -> Error {
        Error::NoCamera {
            reason: format!(
                "the bus was enumerated and holds no IIDC camera; {}",
                super::bus_diagnosis()
            ),
        }
    }

    /// Opens the camera with `guid`.
    pub fn open(&self, guid: u64) -> Result<Camera, Error> {
        let ids = self.enumerate()?;
        if ids.is_empty() {
            return Err(Self::no_camera());
        }
        if !ids.iter().any(|id| id.guid == guid) {
            return Err(Error::CameraNotFound {
                guid,
                present: guid_list(&ids),
            });
        }
        self.open_raw(guid)
    }

    /// Opens the camera with `guid`, or with `None` the only Ladybug3 on the bus.
    pub fn open_ladybug(&self, guid: Option<u64>) -> Result<Camera, Error> {
        if let Some(guid) = guid {
            let camera = self.open(guid)?;
            if !camera.description().is_ladybug3() {
                log::warn!(
                    "camera {guid:#018x} is a {:?}, not a Ladybug3",
                    camera.description().model
                );
            }
            return Ok(camera);
        }
        let ids = self.enumerate()?;
        if ids.is_empty() {
            return Err(Self::no_camera());
        }
        let mut ladybugs = Vec::new();
        let mut others = Vec::new();
        for id in &ids {
            match self.open_raw(id.guid) {
                Ok(c) if c.description().is_ladybug3() => ladybugs.push(c),
                Ok(c) => others.push(format!("{:#018x} {:?}", id.guid, c.description().model)),
                Err(e) => others.push(format!("{:#018x} (unopenable: {e})", id.guid)),
            }
        }
        match ladybugs.len() {
            0 => Err(Error::NoLadybug {
                found: others.join(", "),
            }),
            1 => Ok(ladybugs.remove(0)),
            n => Err(Error::SeveralLadybugs {
                count: n,
                guids: ladybugs
                    .iter()
                    .map(|c| format!("{:#018x}", c.guid()))
                    .collect::<Vec<_>>()
                    .join(", "),
            }),
        }
    }
}

fn guid_list(ids: &[CameraId]) -> String {
    ids.iter()
        .map(|id| format!("{:#018x}", id.guid))
        .collect::<Vec<_>>()
        .join(", ")
}

/// An opened camera (`dc1394camera_t`).
pub struct Camera {
    raw: NonNull<ffi::dc1394camera_t>,
    _context: Arc<ContextInner>,
}

// SAFETY: a camera handle may be used from any thread as long as calls are not concurrent;
// `Camera` is not `Sync` and is used through one owner at a time.
unsafe impl Send for Camera {}

impl Drop for Camera {
    fn drop(&mut self) {
        // SAFETY: `raw` came from dc1394_camera_new and is freed once; a Capture owning this
        // camera has stopped capture in its own drop, which runs first.
        unsafe { ffi::dc1394_camera_free(self.raw.as_ptr()) }
    }
}

fn c_string(p: *const c_char) -> String {
    if p.is_null() {
        return String::new();
    }
    // SAFETY: libdc1394 fills vendor/model with NUL-terminated strings it owns for the life
    // of the camera.
    unsafe { CStr::from_ptr(p) }.to_string_lossy().into_owned()
}

impl Camera {
    fn ptr(&self) -> *mut ffi::dc1394camera_t {
        self.raw.as_ptr()
    }

    fn fields(&self) -> &ffi::dc1394camera_t {
        // SAFETY: the struct is valid while the camera lives; libdc1394 does not change these
        // identity fields after dc1394_camera_new.
        unsafe { self.raw.as_ref() }
    }

    /// The camera's GUID.
    pub fn guid(&self) -> u64 {
        self.fields().guid
    }

    /// Identity and capabilities from the config ROM.
    pub fn description(&self) -> CameraDescription {
        let f = self.fields();
        CameraDescription {
            guid: f.guid,
            unit: f.unit,
            vendor: c_string(f.vendor),
            model: c_string(f.model),
            vendor_id: f.vendor_id,
            model_id: f.model_id,
            bmode_capable: f.bmode_capable != ffi::DC1394_FALSE,
        }
    }

    /// Every video mode the camera lists (`dc1394video_mode_t` values).
    pub fn supported_modes(&self) -> Result<Vec<u32>, Error> {
        let mut modes = ffi::dc1394video_modes_t {
            num: 0,
            modes: [0; ffi::DC1394_VIDEO_MODE_NUM],
        };
        check("dc1394_video_get_supported_modes", {
            // SAFETY: camera valid; `modes` is a valid struct to fill.
            unsafe { ffi::dc1394_video_get_supported_modes(self.ptr(), &mut modes) }
        })?;
        let n = (modes.num as usize).min(ffi::DC1394_VIDEO_MODE_NUM);
        Ok(modes.modes[..n].to_vec())
    }

    /// What the camera says about Format7 mode `index` (0..7).
    pub fn format7_info(&self, index: u8) -> Result<Format7ModeInfo, Error> {
        let mode = format7_mode(index);
        let (mut w, mut h, mut coding, mut unit, mut max) = (0u32, 0u32, 0u32, 0u32, 0u32);
        check(
            &format!("dc1394_format7_get_max_image_size(FORMAT7_{index})"),
            {
                // SAFETY: camera valid; out-pointers are valid locals.
                unsafe { ffi::dc1394_format7_get_max_image_size(self.ptr(), mode, &mut w, &mut h) }
            },
        )?;
        check(
            &format!("dc1394_format7_get_color_coding(FORMAT7_{index})"),
            {
                // SAFETY: camera valid; out-pointers are valid locals.
                unsafe { ffi::dc1394_format7_get_color_coding(self.ptr(), mode, &mut coding) }
            },
        )?;
        check(
            &format!("dc1394_format7_get_packet_parameters(FORMAT7_{index})"),
            {
                // SAFETY: camera valid; out-pointers are valid locals.
                unsafe {
                    ffi::dc1394_format7_get_packet_parameters(self.ptr(), mode, &mut unit, &mut max)
                }
            },
        )?;
        Ok(Format7ModeInfo {
            index,
            max_width: w,
            max_height: h,
            color_coding: coding,
            packet_unit_bytes: unit,
            packet_max_bytes: max,
        })
    }

    /// Reads one control register (offset from the IIDC command base).
    pub fn read_register(&self, offset: u64) -> Result<u32, Error> {
        let mut value = 0u32;
        check(&format!("dc1394_get_control_registers({offset:#x})"), {
            // SAFETY: camera valid; one u32 to fill.
            unsafe { ffi::dc1394_get_control_registers(self.ptr(), offset, &mut value, 1) }
        })?;
        Ok(value)
    }

    /// Writes one control register.
    pub fn write_register(&mut self, offset: u64, value: u32) -> Result<(), Error> {
        check(
            &format!("dc1394_set_control_registers({offset:#x}, {value:#010x})"),
            {
                // SAFETY: camera valid; one u32 to read from.
                unsafe { ffi::dc1394_set_control_registers(self.ptr(), offset, &value, 1) }
            },
        )
    }

    /// The Ladybug-specific registers.
    pub fn ladybug_registers(&self) -> Result<LadybugRegisters, Error> {
        Ok(LadybugRegisters {
            jpeg_ctrl: self.read_register(reg::JPEG_CTRL)?,
            jpeg_buffer_usage: self.read_register(reg::JPEG_BUFFER_USAGE)?,
            image_selection: self.read_register(reg::IMAGE_SELECTION)?,
            frame_info: self.read_register(reg::FRAME_INFO)?,
            serial_base: self.read_register(reg::SERIAL_BASE)?,
            serial_head: self.read_register(reg::SERIAL_HEAD)?,
        })
    }

    /// Everything `truthcart camera info` shows; unreadable items are errors in place.
    pub fn report(&self) -> CameraReport {
        let video_modes = self.supported_modes();
        let format7 = match &video_modes {
            Ok(modes) => modes
                .iter()
                .filter_map(|&m| format7_index(m))
                .map(|i| self.format7_info(i))
                .collect(),
            Err(_) => Vec::new(),
        };
        CameraReport {
            description: self.description(),
            video_modes,
            format7,
            registers: self.ladybug_registers(),
        }
    }

    /// Sets the camera up for `settings` (1394B + S800 when the camera can, Format7 mode, image
    /// size, packet size, JPEG quality and buffer usage, image selection, FRAME_INFO, frame
    /// rate). Touches nothing that capture needs to undo.
    pub fn configure(&mut self, settings: &CaptureSettings) -> Result<Format7Setup, Error> {
        settings.validate()?;
        let guid = self.guid();
        let mode = settings.mode;
        let index = mode.format7_index();
        let vmode = format7_mode(index);
        let offered = self.supported_modes()?;
        if !offered.contains(&vmode) {
            let offered = offered
                .iter()
                .filter_map(|&m| format7_index(m))
                .map(|i| format!("FORMAT7_{i}"))
                .collect::<Vec<_>>();
            return Err(Error::ModeNotSupported {
                guid,
                mode,
                offered: offered.join(", "),
            });
        }
        let cam = self.ptr();
        if self.description().bmode_capable {
            check("dc1394_video_set_operation_mode(1394B)", {
                // SAFETY: camera valid; plain enum arguments.
                unsafe {
                    ffi::dc1394_video_set_operation_mode(cam, ffi::DC1394_OPERATION_MODE_1394B)
                }
            })?;
            check("dc1394_video_set_iso_speed(S800)", {
                // SAFETY: camera valid; plain enum arguments.
                unsafe { ffi::dc1394_video_set_iso_speed(cam, ffi::DC1394_ISO_SPEED_800) }
            })?;
        } else {
            log::warn!(
                "camera {guid:#018x} is not 1394b-capable: capturing at S400 in legacy mode"
            );
            check("dc1394_video_set_operation_mode(LEGACY)", {
                // SAFETY: camera valid; plain enum arguments.
                unsafe {
                    ffi::dc1394_video_set_operation_mode(cam, ffi::DC1394_OPERATION_MODE_LEGACY)
                }
            })?;
            check("dc1394_video_set_iso_speed(S400)", {
                // SAFETY: camera valid; plain enum arguments.
                unsafe { ffi::dc1394_video_set_iso_speed(cam, ffi::DC1394_ISO_SPEED_400) }
            })?;
        }
        check(&format!("dc1394_video_set_mode(FORMAT7_{index})"), {
            // SAFETY: camera valid; a mode it lists.
            unsafe { ffi::dc1394_video_set_mode(cam, vmode) }
        })?;

        let info = self.format7_info(index)?;
        let height = match (mode.is_jpeg(), settings.container_height) {
            (true, Some(h)) => h.min(info.max_height),
            _ => info.max_height,
        };
        let width = info.max_width;
        check(
            &format!("dc1394_format7_set_image_position(FORMAT7_{index}, 0, 0)"),
            {
                // SAFETY: camera valid; values within the mode's maximum.
                unsafe { ffi::dc1394_format7_set_image_position(cam, vmode, 0, 0) }
            },
        )?;
        check(
            &format!("dc1394_format7_set_image_size(FORMAT7_{index}, {width}x{height})"),
            {
                // SAFETY: camera valid; values within the mode's maximum.
                unsafe { ffi::dc1394_format7_set_image_size(cam, vmode, width, height) }
            },
        )?;
        let packet_size = match settings.packet_size {
            Some(p) => p,
            None => {
                let mut p = 0u32;
                check(
                    &format!("dc1394_format7_get_recommended_packet_size(FORMAT7_{index})"),
                    {
                        // SAFETY: camera valid; out-pointer valid.
                        unsafe {
                            ffi::dc1394_format7_get_recommended_packet_size(cam, vmode, &mut p)
                        }
                    },
                )?;
                if p == 0 {
                    // Some firmware reports no recommendation: the largest packet is what
                    // S800 capture wants anyway.
                    info.packet_max_bytes
                } else {
                    p
                }
            }
        };
        check(
            &format!("dc1394_format7_set_packet_size(FORMAT7_{index}, {packet_size})"),
            {
                // SAFETY: camera valid.
                unsafe { ffi::dc1394_format7_set_packet_size(cam, vmode, packet_size) }
            },
        )?;
        let mut total_bytes = 0u64;
        check(
            &format!("dc1394_format7_get_total_bytes(FORMAT7_{index})"),
            {
                // SAFETY: camera valid; out-pointer valid.
                unsafe { ffi::dc1394_format7_get_total_bytes(cam, vmode, &mut total_bytes) }
            },
        )?;

        if mode.is_jpeg() {
            let ctrl = self.read_register(reg::JPEG_CTRL)?;
            if ctrl & reg::PRESENCE == 0 {
                log::warn!(
                    "camera {guid:#018x} has no JPEG_CTRL register: JPEG quality left as is"
                );
            } else {
                self.write_register(reg::JPEG_CTRL, jpeg_ctrl_value(ctrl, settings.jpeg_quality))?;
            }
            if let Some(usage) = settings.jpeg_buffer_usage {
                self.write_register(reg::JPEG_BUFFER_USAGE, usage as u32)?;
            }
        }
        if let Some(selection) = settings.image_selection {
            self.write_register(reg::IMAGE_SELECTION, selection)?;
        }
        let frame_info = self.read_register(reg::FRAME_INFO)?;
        let stamp_embedded = if frame_info & reg::PRESENCE == 0 {
            log::warn!(
                "camera {guid:#018x} has no FRAME_INFO register: frames carry no cycle-time stamp, \
                 host times come from libdc1394's frame timestamp"
            );
            false
        } else {
            self.write_register(
                reg::FRAME_INFO,
                frame_info_value(frame_info, settings.embed_cycle_time),
            )?;
            settings.embed_cycle_time
        };
        if let Some(hz) = settings.frame_rate_hz {
            self.set_frame_rate(hz)?;
        }
        if let JpegQuality::Manual(q) = settings.jpeg_quality {
            log::debug!("camera {guid:#018x}: JPEG quality {q} %");
        }
        Ok(Format7Setup {
            mode,
            width,
            height,
            packet_size,
            total_bytes,
            stamp_embedded,
        })
    }

    /// Sets the absolute frame rate through the IIDC FRAME_RATE feature.
    fn set_frame_rate(&mut self, hz: f32) -> Result<(), Error> {
        let cam = self.ptr();
        let feature = ffi::DC1394_FEATURE_FRAME_RATE;
        check("dc1394_feature_set_power(FRAME_RATE, ON)", {
            // SAFETY: camera valid; plain arguments.
            unsafe { ffi::dc1394_feature_set_power(cam, feature, ffi::DC1394_ON) }
        })
        .or_else(|e| match e.code() {
            // Cameras whose frame rate cannot be switched off say so; that is fine.
            Some(ErrorCode::FunctionNotSupported) => Ok(()),
            _ => Err(e),
        })?;
        check("dc1394_feature_set_mode(FRAME_RATE, MANUAL)", {
            // SAFETY: camera valid; plain arguments.
            unsafe { ffi::dc1394_feature_set_mode(cam, feature, ffi::DC1394_FEATURE_MODE_MANUAL) }
        })?;
        check("dc1394_feature_set_absolute_control(FRAME_RATE, ON)", {
            // SAFETY: camera valid; plain arguments.
            unsafe { ffi::dc1394_feature_set_absolute_control(cam, feature, ffi::DC1394_ON) }
        })?;
        check(
            &format!("dc1394_feature_set_absolute_value(FRAME_RATE, {hz})"),
            {
                // SAFETY: camera valid; plain arguments.
                unsafe { ffi::dc1394_feature_set_absolute_value(cam, feature, hz) }
            },
        )
    }
}

/// The `dc1394video_mode_t` of Format7 mode `index`.
pub const fn format7_mode(index: u8) -> u32 {
    ffi::DC1394_VIDEO_MODE_FORMAT7_0 + index as u32
}

/// The Format7 mode number of a `dc1394video_mode_t`, if it is a Format7 mode.
pub const fn format7_index(mode: u32) -> Option<u8> {
    if mode >= ffi::DC1394_VIDEO_MODE_FORMAT7_0 && mode <= ffi::DC1394_VIDEO_MODE_FORMAT7_7 {
        Some((mode - ffi::DC1394_VIDEO_MODE_FORMAT7_0) as u8)
    } else {
        None
    }
}

/// A running capture: DMA buffers allocated, transmission on. Owns its camera; dropping it
/// stops transmission and capture (errors are logged), [`Capture::stop`] does the same and
/// reports them.
pub struct Capture {
    camera: Camera,
    setup: Format7Setup,
    fd: c_int,
    transmitting: bool,
    stopped: bool,
}

impl Capture {
    /// Configures `camera` for `settings`, allocates `settings.dma_buffers` DMA buffers and
    /// starts transmission. On any error everything done so far is undone (the camera is
    /// freed with the error).
    pub fn start(mut camera: Camera, settings: &CaptureSettings) -> Result<Capture, Error> {
        let setup = camera.configure(settings)?;
        check(
            &format!("dc1394_capture_setup({} DMA buffers)", settings.dma_buffers),
            {
                // SAFETY: camera valid and configured; capture is not running.
                unsafe {
                    ffi::dc1394_capture_setup(
                        camera.ptr(),
                        settings.dma_buffers,
                        ffi::DC1394_CAPTURE_FLAGS_DEFAULT,
                    )
                }
            },
        )?;
        // From here on, dropping `capture` runs dc1394_capture_stop.
        let mut capture = Capture {
            camera,
            setup,
            fd: -1,
            transmitting: false,
            stopped: false,
        };
        // SAFETY: capture is set up, so the camera has a capture fd.
        capture.fd = unsafe { ffi::dc1394_capture_get_fileno(capture.camera.ptr()) };
        if capture.fd < 0 {
            return Err(Error::Poll(std::io::Error::new(
                std::io::ErrorKind::NotFound,
                "dc1394_capture_get_fileno returned no descriptor",
            )));
        }
        check("dc1394_video_set_transmission(ON)", {
            // SAFETY: camera valid and capturing.
            unsafe { ffi::dc1394_video_set_transmission(capture.camera.ptr(), ffi::DC1394_ON) }
        })?;
        capture.transmitting = true;
        Ok(capture)
    }

    /// The camera.
    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// How the capture was set up.
    pub fn setup(&self) -> Format7Setup {
        self.setup
    }

    /// Waits up to `timeout` for the next frame: `Ok(None)` on timeout. Never blocks longer:
    /// frames are taken with `DC1394_CAPTURE_POLICY_POLL` after `poll`ing the capture fd.
    pub fn dequeue(&mut self, timeout: Duration) -> Result<Option<DmaFrame<'_>>, Error> {
        let deadline = Instant::now() + timeout;
        loop {
            let mut frame: *mut ffi::dc1394video_frame_t = ptr::null_mut();
            // SAFETY: camera valid and capturing; POLICY_POLL returns at once; `frame` is an
            // out-pointer set to a ring buffer (or left NULL when none is ready).
            check("dc1394_capture_dequeue(POLL)", {
                // SAFETY: camera valid and capturing.
                unsafe {
                    ffi::dc1394_capture_dequeue(
                        self.camera.ptr(),
                        ffi::DC1394_CAPTURE_POLICY_POLL,
                        &mut frame,
                    )
                }
            })?;
            if let Some(frame) = NonNull::new(frame) {
                return Ok(Some(DmaFrame {
                    capture: self,
                    frame,
                }));
            }
            let remaining = deadline.saturating_duration_since(Instant::now());
            if remaining.is_zero() || !wait_readable(self.fd, remaining).map_err(Error::Poll)? {
                return Ok(None);
            }
        }
    }

    /// Reads the bus cycle timer and the host wall clock together (`dc1394_read_cycle_timer`):
    /// (cycle time, CLOCK_REALTIME microseconds).
    pub fn read_cycle_timer(&self) -> Result<(CycleTime, u64), Error> {
        let (mut cycle, mut local_us) = (0u32, 0u64);
        check("dc1394_read_cycle_timer", {
            // SAFETY: camera valid; out-pointers valid.
            unsafe { ffi::dc1394_read_cycle_timer(self.camera.ptr(), &mut cycle, &mut local_us) }
        })?;
        Ok((CycleTime::from_raw(cycle), local_us))
    }

    fn shutdown(&mut self) -> Result<(), Error> {
        if self.stopped {
            return Ok(());
        }
        self.stopped = true;
        let mut first = Ok(());
        if self.transmitting {
            self.transmitting = false;
            first = check("dc1394_video_set_transmission(OFF)", {
                // SAFETY: camera valid; transmission was switched on by `start`.
                unsafe { ffi::dc1394_video_set_transmission(self.camera.ptr(), ffi::DC1394_OFF) }
            });
        }
        // Stop capture even if switching transmission off failed, or the DMA buffers leak.
        let second = check("dc1394_capture_stop", {
            // SAFETY: capture was set up by `start` and is stopped once.
            unsafe { ffi::dc1394_capture_stop(self.camera.ptr()) }
        });
        first.and(second)
    }

    /// Stops transmission and capture, reporting errors; the camera is freed.
    pub fn stop(mut self) -> Result<(), Error> {
        self.shutdown()
    }
}

impl Drop for Capture {
    fn drop(&mut self) {
        if let Err(e) = self.shutdown() {
            log::error!("camera {:#018x}: stopping capture: {e}", self.camera.guid());
        }
    }
}

/// A frame dequeued from the DMA ring. Its buffer is returned to the ring when this is
/// dropped: copy what you need first.
pub struct DmaFrame<'c> {
    capture: &'c Capture,
    frame: NonNull<ffi::dc1394video_frame_t>,
}

impl DmaFrame<'_> {
    fn fields(&self) -> &ffi::dc1394video_frame_t {
        // SAFETY: the frame struct belongs to libdc1394's ring and stays valid and unchanged
        // until it is enqueued again in Drop.
        unsafe { self.frame.as_ref() }
    }

    /// The frame buffer, `frame->image[0..total_bytes]`.
    pub fn data(&self) -> &[u8] {
        let f = self.fields();
        if f.image.is_null() {
            return &[];
        }
        // Never trust total_bytes beyond what was allocated.
        let len = if f.allocated_image_bytes != 0 {
            f.total_bytes.min(f.allocated_image_bytes)
        } else {
            f.total_bytes
        };
        // SAFETY: `image` points to a DMA buffer of at least `len` bytes that stays mapped
        // and untouched by the kernel until this frame is enqueued.
        unsafe { std::slice::from_raw_parts(f.image, len as usize) }
    }

    /// libdc1394's host wall-clock timestamp of the frame, microseconds since the epoch.
    pub fn timestamp_us(&self) -> u64 {
        self.fields().timestamp
    }

    /// libdc1394's count of frames waiting behind this one (0 on the juju stack).
    pub fn frames_behind(&self) -> u32 {
        self.fields().frames_behind
    }

    /// Position of this buffer in the DMA ring.
    pub fn ring_index(&self) -> u32 {
        self.fields().id
    }

    /// The video mode the frame was captured in, if truthcart knows it.
    pub fn mode(&self) -> Option<Mode> {
        format7_index(self.fields().video_mode).and_then(Mode::from_format7_index)
    }

    /// Whether libdc1394 flags the frame as corrupt (incomplete DMA).
    pub fn is_corrupt(&self) -> bool {
        // SAFETY: camera and frame valid; the frame belongs to this camera's ring.
        let corrupt = unsafe {
            ffi::dc1394_capture_is_frame_corrupt(self.capture.camera.ptr(), self.frame.as_ptr())
        };
        corrupt != ffi::DC1394_FALSE
    }

    /// Reads the cycle timer while holding the frame (see [`Capture::read_cycle_timer`]).
    pub fn read_cycle_timer(&self) -> Result<(CycleTime, u64), Error> {
        self.capture.read_cycle_timer()
    }
}

impl Drop for DmaFrame<'_> {
    fn drop(&mut self) {
        // SAFETY: the frame was dequeued from this camera's ring and is enqueued once.
        let err =
            unsafe { ffi::dc1394_capture_enqueue(self.capture.camera.ptr(), self.frame.as_ptr()) };
        if let Err(e) = check("dc1394_capture_enqueue", err) {
            log::error!("{e}");
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Against the real library: a context, an enumeration (0 cameras here), freed on drop.
    /// `dc1394_new` may also return NULL where no 1394 stack is usable: then the error must
    /// be the typed "no IEEE-1394 bus" one.
    #[test]
    fn context_enumerate_and_free() {
        match Context::new() {
            Ok(ctx) => {
                let ids = ctx
                    .enumerate()
                    .expect("enumeration of an empty bus succeeds");
                if ids.is_empty() {
                    let e = ctx.open_ladybug(None).err().expect("no camera");
                    assert!(matches!(e, Error::NoCamera { .. }), "{e}");
                    assert!(
                        e.to_string().starts_with("no IEEE-1394 camera found"),
                        "{e}"
                    );
                    let e = ctx.open(0x00b0_9d01_00a1_b2c3).err().expect("no camera");
                    assert!(matches!(e, Error::NoCamera { .. }), "{e}");
                }
                // Two contexts at once, freed in either order.
                let second = Context::new().expect("second context");
                drop(ctx);
                assert!(second.enumerate().is_ok());
            }
            Err(e) => {
                assert!(matches!(e, Error::NoBus { .. }), "{e}");
                assert!(e.to_string().contains("no IEEE-1394 bus"), "{e}");
            }
        }
    }

    #[test]
    fn every_error_code_maps_to_a_typed_error_with_the_librarys_message() {
        assert!(check("op", 0).is_ok());
        for code in ErrorCode::ALL {
            let e = check("dc1394_test_op", code.raw()).unwrap_err();
            let Error::Call {
                op,
                code: c,
                message,
            } = &e
            else {
                panic!("{e:?}")
            };
            assert_eq!(op, "dc1394_test_op");
            assert_eq!(*c, code);
            assert!(
                !message.is_empty() && !message.starts_with("unknown"),
                "{code:?}: {message}"
            );
        }
        let e = check("x", ffi::dc1394error_t::from(-12)).unwrap_err();
        assert_eq!(
            e.to_string(),
            "x: RAW1394 failure [DC1394_RAW1394_FAILURE (-12)]"
        );
        // A code the library does not know is still typed, with a message of our own.
        let e = check("x", -99).unwrap_err();
        assert_eq!(e.code(), Some(ErrorCode::Unknown(-99)));
        assert!(e.to_string().contains("unknown libdc1394 error -99"), "{e}");
    }

    #[test]
    fn format7_mode_numbers_map_both_ways() {
        for i in 0..8u8 {
            assert_eq!(format7_index(format7_mode(i)), Some(i));
        }
        assert_eq!(format7_mode(7), ffi::DC1394_VIDEO_MODE_FORMAT7_7);
        assert_eq!(format7_index(ffi::DC1394_VIDEO_MODE_MIN), None);
    }
}
