//! Recorded sessions: a directory of camera frames with their timestamps,
//! intrinsics, IMU gravity, the tracker's (VIO) poses and, optionally, the
//! ground-truth pose on a floorplan. `docs/recording-format.md` is the
//! specification; this module reads and writes it.
//!
//! ```text
//! session/
//!   session.json    header: schema, version, camera intrinsics, floorplan, ...
//!   frames.jsonl    one JSON object per frame and line, in time order
//!   frames/         the images (JPEG or PNG), named by frames.jsonl
//! ```
//!
//! Reading streams: [`Recording::open`] reads the header only, [`Recording::frames`]
//! parses `frames.jsonl` line by line and [`Recording::load_image`] decodes one
//! image when asked, so a long recording is never loaded whole.
//!
//! Frames (see the specification for the details):
//! * `gravity`: the IMU's gravity vector in the **camera frame of the image**
//!   (x right, y down, z along the optical axis), any magnitude (m/s² usually);
//! * `vio`: the tracker's pose of the camera, `world_from_camera`, position in
//!   metres and a unit quaternion `[x, y, z, w]`, with the camera axes and the
//!   gravity-aligned, y-up world of ARKit's `ARCamera.transform` and ARCore's
//!   `Camera.getPose()` (camera x right, y up, looking along −z);
//! * `truth`: optionally, the camera's pose on the floorplan ([`Pose2`], world
//!   frame of the floorplan: metres, yaw counter-clockwise from +x).

use std::io::{BufRead, BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};

use crate::error::{Error, Result};
use crate::geometry::{Motion2, Pose2};

/// The schema name every `session.json` carries.
pub const SCHEMA: &str = "f3loc.recording";
/// The format version this build reads and writes.
pub const VERSION: u32 = 1;

pub use crate::camera::Intrinsics;

/// The header of a recording (`session.json`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Header {
    /// Always [`SCHEMA`].
    pub schema: String,
    /// The format version ([`VERSION`]).
    pub version: u32,
    /// Intrinsics of every frame's image.
    pub camera: Intrinsics,
    /// The floorplan's map_server YAML, relative to the recording's directory.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub floorplan: Option<String>,
    /// The venue's `venue.yaml` (several levels, [`crate::Venue::load`]),
    /// relative to the recording's directory, for a walk through a venue;
    /// `floorplan` is then the level it starts on.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub venue: Option<String>,
    /// Free text: the device, the app, the simulator and its seed.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub source: Option<String>,
    /// Extra data a producer wants to keep (ignored by the reader).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub extra: Option<serde_json::Value>,
    /// A depth sensor's images beside the photographs (each frame's
    /// `depth`), when the device has one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth: Option<DepthStream>,
}

/// A recording's depth images ([`Header::depth`]): 16-bit grey PNGs of
/// z-depth, registered to the photographs' camera (the same camera frame,
/// pose and gravity; their own size and intrinsics), 0 = no measurement.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DepthStream {
    /// Intrinsics of the depth images, pixels.
    pub camera: Intrinsics,
    /// Metres per unit of the PNGs' values (0.001: millimetres, the default).
    #[serde(default = "DepthStream::default_scale")]
    pub scale_m: f64,
}

impl DepthStream {
    fn default_scale() -> f64 {
        1e-3
    }
}

/// A decoded depth image of a recording: z-depth, metres, row-major, NaN
/// where there is no measurement.
#[derive(Debug, Clone, PartialEq)]
pub struct DepthMap {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// `width × height` z-depths, metres.
    pub metres: Vec<f32>,
}

impl DepthMap {
    /// The map as a borrowed [`crate::DepthImage`].
    pub fn view(&self) -> Result<crate::depth::DepthImage<'_>> {
        crate::depth::DepthImage::metres(&self.metres, self.width, self.height)
    }
}

impl Header {
    /// A version-1 header for a camera.
    pub fn new(camera: Intrinsics) -> Header {
        Header {
            schema: SCHEMA.into(),
            version: VERSION,
            camera,
            floorplan: None,
            venue: None,
            source: None,
            extra: None,
            depth: None,
        }
    }
}

/// A tracker pose: `world_from_camera` in the tracker's frame (see the module
/// documentation): position in metres, unit quaternion `[x, y, z, w]`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct VioPose {
    /// Position of the camera in the tracker's world, metres.
    pub p: [f64; 3],
    /// Orientation, unit quaternion `[x, y, z, w]`.
    pub q: [f64; 4],
}

impl VioPose {
    /// The orientation (`world_from_camera`).
    pub fn rotation(&self) -> UnitQuaternion<f64> {
        let [x, y, z, w] = self.q;
        UnitQuaternion::new_normalize(Quaternion::new(w, x, y, z))
    }

    /// The pose as an isometry `world_from_camera` (metres).
    pub fn isometry(&self) -> Isometry3<f64> {
        Isometry3::from_parts(Translation3::from(Vector3::from(self.p)), self.rotation())
    }

    /// The tracker pose of the isometry `world_from_camera` (metres).
    pub fn from_isometry(iso: &Isometry3<f64>) -> VioPose {
        let q = iso.rotation.quaternion();
        VioPose {
            p: iso.translation.vector.into(),
            q: [q.i, q.j, q.k, q.w],
        }
    }

    /// The pose reduced to the horizontal plane of the tracker's y-up world:
    /// x = world x, y = −world z (so that the plane is right-handed seen from
    /// above), yaw = the heading of the camera's viewing direction (−z of the
    /// camera) projected on that plane, counter-clockwise. `None` when the
    /// camera looks straight up or down (no heading).
    pub fn planar(&self) -> Option<Pose2> {
        // The viewing direction, −z of the camera, in the world.
        let f = self.rotation() * -Vector3::z();
        let (hx, hy) = (f.x, -f.z);
        if hx.hypot(hy) < 1e-6 {
            return None;
        }
        Some(Pose2::new(self.p[0], -self.p[2], hy.atan2(hx)))
    }

    /// Gravity in the camera frame of this pose (x right, y down, z forward,
    /// m/s²: what [`crate::CameraFrame::gravity`] takes) for a tracker whose
    /// world is gravity-aligned with +y up, as ARKit's and ARCore's are.
    pub fn gravity(&self) -> [f64; 3] {
        // World gravity into the camera's axes (x right, y up, z backwards),
        // then into x right, y down, z forward.
        let g = self.rotation().inverse() * Vector3::new(0.0, -9.81, 0.0);
        [g.x, -g.y, -g.z]
    }

    /// Checks that the pose is usable: finite, and a quaternion that is not
    /// (near) zero. Errors name `world_from_camera`.
    pub fn check(&self) -> Result<()> {
        if self.p.iter().chain(&self.q).any(|v| !v.is_finite()) {
            return Err(Error::invalid(
                "world_from_camera",
                format!("{self:?} has a non-finite component"),
            ));
        }
        let n = self.q.iter().map(|v| v * v).sum::<f64>().sqrt();
        if n < 1e-6 {
            return Err(Error::invalid(
                "world_from_camera",
                format!(
                    "the rotation {:?} is not a quaternion (norm {n:.1e})",
                    self.q
                ),
            ));
        }
        Ok(())
    }

    /// The planar motion from `earlier` to `self`, in the body frame of
    /// `earlier` (forward along its heading, left, yaw counter-clockwise): what
    /// the localizer's motion update takes.
    pub fn motion_since(&self, earlier: &VioPose) -> Option<Motion2> {
        Some(earlier.planar()?.motion_to(&self.planar()?))
    }
}

/// One frame's metadata (a line of `frames.jsonl`).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Frame {
    /// 0, 1, 2, … in order.
    pub index: u64,
    /// Capture time, seconds (any epoch, strictly increasing).
    pub t: f64,
    /// The image file, relative to the recording's directory.
    pub image: String,
    /// Gravity in the camera frame of the image (x right, y down, z forward), any magnitude.
    pub gravity: [f64; 3],
    /// The tracker's pose of the camera.
    pub vio: VioPose,
    /// Ground truth on the floorplan (world frame of the floorplan), when known.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub truth: Option<Pose2>,
    /// Training labels a simulator may add (e.g. per-column floorplan depth).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub labels: Option<serde_json::Value>,
    /// The depth sensor's image of this frame (a 16-bit PNG, relative to the
    /// recording's directory; [`Header::depth`] describes it), when there is one.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub depth: Option<String>,
}

impl Frame {
    /// The record of a frame an app pushed: its time (seconds), gravity (its
    /// camera frame) and tracker pose; the image's (and a depth image's)
    /// name is filled in when it is written.
    fn pushed(t: f64, gravity: [f64; 3], vio: &VioPose) -> Frame {
        Frame {
            index: 0,
            t,
            image: String::new(),
            gravity,
            vio: *vio,
            truth: None,
            labels: None,
            depth: None,
        }
    }

    /// The true rays of a simulated frame (its `rays` label, from `f3loc
    /// sim`): the 11 horizontal distances from the camera to the plan's first
    /// wall, metres, left to right, 10° apart about the heading — what
    /// [`crate::Localizer::push_rays`] takes. `None` without that label.
    pub fn true_rays(&self) -> Option<Vec<f32>> {
        let rays = self.labels.as_ref()?.get("rays")?.as_array()?;
        rays.iter().map(|r| r.as_f64().map(|r| r as f32)).collect()
    }

    /// The ground truth's venue level (the `level` label of `f3loc sim
    /// --venue`: the IMDF id of the level whose floor is nearest below the
    /// camera). `None` without that label.
    pub fn true_level(&self) -> Option<&str> {
        self.labels.as_ref()?.get("level")?.as_str()
    }

    /// Checks the frame's own values (not the image).
    fn validate(&self) -> std::result::Result<(), String> {
        if !self.t.is_finite() {
            return Err(format!("timestamp {} is not finite", self.t));
        }
        if self.gravity.iter().any(|g| !g.is_finite()) {
            return Err(format!("gravity {:?} is not finite", self.gravity));
        }
        if self.gravity.iter().map(|g| g * g).sum::<f64>() < 1e-12 {
            return Err("gravity is zero".into());
        }
        if self.vio.p.iter().chain(&self.vio.q).any(|v| !v.is_finite()) {
            return Err("vio pose has a non-finite value".into());
        }
        let n = self.vio.q.iter().map(|v| v * v).sum::<f64>().sqrt();
        if (n - 1.0).abs() > 1e-3 {
            return Err(format!(
                "vio quaternion has norm {n:.6}, expected a unit quaternion"
            ));
        }
        if let Some(p) = &self.truth {
            if !p.is_finite() {
                return Err("truth pose has a non-finite value".into());
            }
        }
        let inside = |p: &str| !(p.is_empty() || Path::new(p).is_absolute() || p.contains(".."));
        if !inside(&self.image) {
            return Err(format!(
                "image `{}` must be a relative path inside the recording",
                self.image
            ));
        }
        if let Some(d) = self.depth.as_deref().filter(|d| !inside(d)) {
            return Err(format!(
                "depth `{d}` must be a relative path inside the recording"
            ));
        }
        Ok(())
    }
}

/// An RGB image, 8 bits per channel, row-major, no padding.
#[derive(Debug, Clone, PartialEq)]
pub struct RgbImage {
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
    /// `width × height × 3` bytes.
    pub data: Vec<u8>,
}

impl RgbImage {
    /// Decodes a PNG or JPEG held in memory into RGB (an alpha channel is
    /// dropped, grey is expanded).
    pub fn decode(bytes: &[u8]) -> Result<RgbImage> {
        let img = image::load_from_memory(bytes)
            .map_err(|e| Error::invalid("image", format!("cannot decode the image: {e}")))?;
        let rgb = img.to_rgb8();
        let (width, height) = rgb.dimensions();
        Ok(RgbImage {
            width,
            height,
            data: rgb.into_raw(),
        })
    }

    /// The image as a borrowed [`crate::ImageView`] (RGB8, rows packed);
    /// fails only when `data` is not `width × height × 3` bytes.
    pub fn view(&self) -> Result<crate::camera::ImageView<'_>> {
        crate::camera::ImageView::new(
            &self.data,
            self.width,
            self.height,
            self.width as usize * 3,
            crate::camera::PixelFormat::Rgb8,
        )
    }
}

/// A recording opened for reading. See the module documentation.
#[derive(Debug, Clone)]
pub struct Recording {
    dir: PathBuf,
    header: Header,
}

impl Recording {
    /// Opens the recording in `dir`, reading and checking `session.json`.
    pub fn open(dir: impl AsRef<Path>) -> Result<Recording> {
        let dir = dir.as_ref().to_path_buf();
        let path = dir.join("session.json");
        let text = std::fs::read_to_string(&path).map_err(|e| Error::io(&path, e))?;
        let bad = |m: String| Error::Recording {
            path: path.clone(),
            frame: None,
            message: m,
        };
        let v: serde_json::Value =
            serde_json::from_str(&text).map_err(|e| bad(format!("not JSON: {e}")))?;
        if v.get("schema").and_then(|s| s.as_str()) != Some(SCHEMA) {
            return Err(bad(format!(
                "not an f3loc recording (schema should be \"{SCHEMA}\")"
            )));
        }
        match v.get("version").and_then(|s| s.as_u64()) {
            Some(n) if n == VERSION as u64 => {}
            Some(n) => {
                return Err(bad(format!(
                    "schema version {n} is unknown; this build reads version {VERSION}"
                )))
            }
            None => return Err(bad("missing schema version".into())),
        }
        let header: Header =
            serde_json::from_value(v).map_err(|e| bad(format!("bad header: {e}")))?;
        header.camera.validate().map_err(bad)?;
        if let Some(d) = &header.depth {
            d.camera
                .validate()
                .map_err(|m| bad(format!("depth stream: {m}")))?;
            if !(d.scale_m.is_finite() && d.scale_m > 0.0) {
                return Err(bad(format!(
                    "depth stream: scale_m {} must be positive",
                    d.scale_m
                )));
            }
        }
        Ok(Recording { dir, header })
    }

    /// The header.
    pub fn header(&self) -> &Header {
        &self.header
    }

    /// The recording's directory.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The floorplan's YAML path, when the header names one.
    pub fn floorplan_path(&self) -> Option<PathBuf> {
        self.header.floorplan.as_ref().map(|f| self.dir.join(f))
    }

    /// The venue's `venue.yaml` the header names (a walk through a venue's
    /// levels), as a path.
    pub fn venue_path(&self) -> Option<PathBuf> {
        self.header.venue.as_ref().map(|f| self.dir.join(f))
    }

    /// The frames, parsed lazily from `frames.jsonl`. Each item is checked:
    /// indices in order, timestamps strictly increasing, finite values, unit
    /// quaternions. An error names the file and the frame, and ends the iteration.
    pub fn frames(&self) -> Result<FrameIter> {
        let path = self.dir.join("frames.jsonl");
        let f = std::fs::File::open(&path).map_err(|e| Error::io(&path, e))?;
        Ok(FrameIter {
            path,
            lines: BufReader::new(f),
            line: String::new(),
            next_index: 0,
            last_t: None,
            done: false,
        })
    }

    /// Decodes the image of `frame` into RGB. Errors name the image file and
    /// the frame: missing, undecodable, or not of the header's size.
    pub fn load_image(&self, frame: &Frame) -> Result<RgbImage> {
        let path = self.dir.join(&frame.image);
        let bad = |m: String| Error::Recording {
            path: path.clone(),
            frame: Some(frame.index),
            message: m,
        };
        let bytes = std::fs::read(&path).map_err(|e| bad(format!("cannot read the image: {e}")))?;
        let img = image::load_from_memory(&bytes)
            .map_err(|e| bad(format!("cannot decode the image: {e}")))?;
        let rgb = img.to_rgb8();
        let (w, h) = rgb.dimensions();
        let cam = &self.header.camera;
        if (w, h) != (cam.width, cam.height) {
            return Err(bad(format!(
                "image is {w} x {h}, the header says {} x {}",
                cam.width, cam.height
            )));
        }
        Ok(RgbImage {
            width: w,
            height: h,
            data: rgb.into_raw(),
        })
    }
}

impl Recording {
    /// Decodes the depth image of `frame` ([`Frame::depth`]) into metres;
    /// `None` when the frame has none. Errors name the file and the frame: a
    /// frame with depth in a recording whose header has no depth stream, a
    /// missing or undecodable file, one that is not 16-bit grey or not of the
    /// depth stream's size.
    pub fn load_depth(&self, frame: &Frame) -> Result<Option<DepthMap>> {
        let Some(file) = &frame.depth else {
            return Ok(None);
        };
        let path = self.dir.join(file);
        let bad = |m: String| Error::Recording {
            path: path.clone(),
            frame: Some(frame.index),
            message: m,
        };
        let Some(stream) = &self.header.depth else {
            return Err(bad(
                "the frame has a depth image but session.json no `depth` stream".into(),
            ));
        };
        let bytes =
            std::fs::read(&path).map_err(|e| bad(format!("cannot read the depth image: {e}")))?;
        let img = image::load_from_memory(&bytes)
            .map_err(|e| bad(format!("cannot decode the depth image: {e}")))?;
        let image::DynamicImage::ImageLuma16(img) = img else {
            return Err(bad(format!(
                "the depth image is {:?}, not 16-bit grey",
                img.color()
            )));
        };
        let (w, h) = img.dimensions();
        if (w, h) != (stream.camera.width, stream.camera.height) {
            return Err(bad(format!(
                "depth image is {w} x {h}, the depth stream says {} x {}",
                stream.camera.width, stream.camera.height
            )));
        }
        let s = stream.scale_m as f32;
        let metres = img
            .into_raw()
            .into_iter()
            .map(|v| if v == 0 { f32::NAN } else { v as f32 * s })
            .collect();
        Ok(Some(DepthMap {
            width: w,
            height: h,
            metres,
        }))
    }
}

/// Iterator over a recording's frames, see [`Recording::frames`].
pub struct FrameIter {
    path: PathBuf,
    lines: BufReader<std::fs::File>,
    line: String,
    next_index: u64,
    last_t: Option<f64>,
    done: bool,
}

impl Iterator for FrameIter {
    type Item = Result<Frame>;

    fn next(&mut self) -> Option<Result<Frame>> {
        if self.done {
            return None;
        }
        loop {
            self.line.clear();
            let n = match self.lines.read_line(&mut self.line) {
                Ok(n) => n,
                Err(e) => {
                    self.done = true;
                    return Some(Err(Error::io(&self.path, e)));
                }
            };
            if n == 0 {
                self.done = true;
                return None;
            }
            if !self.line.trim().is_empty() {
                break;
            }
        }
        let idx = self.next_index;
        let err = |m: String| Error::Recording {
            path: self.path.clone(),
            frame: Some(idx),
            message: m,
        };
        let frame: Frame = match serde_json::from_str(self.line.trim()) {
            Ok(f) => f,
            Err(e) => {
                self.done = true;
                return Some(Err(err(format!("bad frame record: {e}"))));
            }
        };
        let check = || -> std::result::Result<(), String> {
            if frame.index != idx {
                return Err(format!(
                    "index {} out of order (expected {idx})",
                    frame.index
                ));
            }
            frame.validate()?;
            if let Some(t0) = self.last_t {
                if frame.t <= t0 {
                    return Err(format!(
                        "timestamp {} is not after the previous frame's {t0}",
                        frame.t
                    ));
                }
            }
            Ok(())
        };
        if let Err(m) = check() {
            self.done = true;
            return Some(Err(err(m)));
        }
        self.last_t = Some(frame.t);
        self.next_index += 1;
        Some(Ok(frame))
    }
}

/// Image encoding of written frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ImageFormat {
    /// JPEG at the given quality (1–100).
    Jpeg(u8),
    /// Lossless PNG.
    Png,
}

/// Writes a recording, frame by frame. Call [`RecordingWriter::finish`] at the end.
pub struct RecordingWriter {
    dir: PathBuf,
    frames: BufWriter<std::fs::File>,
    format: ImageFormat,
    header: Header,
    next_index: u64,
    last_t: Option<f64>,
}

impl RecordingWriter {
    /// Creates `dir` (and `dir/frames`) and writes `session.json`.
    pub fn create(
        dir: impl AsRef<Path>,
        header: &Header,
        format: ImageFormat,
    ) -> Result<RecordingWriter> {
        let dir = dir.as_ref().to_path_buf();
        header
            .camera
            .validate()
            .map_err(|m| Error::invalid("header", m))?;
        if header.schema != SCHEMA || header.version != VERSION {
            return Err(Error::invalid(
                "header",
                format!("schema must be {SCHEMA} version {VERSION}"),
            ));
        }
        std::fs::create_dir_all(dir.join("frames")).map_err(|e| Error::io(&dir, e))?;
        let hp = dir.join("session.json");
        let text = serde_json::to_string_pretty(header).expect("header serialises");
        std::fs::write(&hp, text + "\n").map_err(|e| Error::io(&hp, e))?;
        let fp = dir.join("frames.jsonl");
        let frames = BufWriter::new(std::fs::File::create(&fp).map_err(|e| Error::io(&fp, e))?);
        Ok(RecordingWriter {
            dir,
            frames,
            format,
            header: header.clone(),
            next_index: 0,
            last_t: None,
        })
    }

    /// Writes a frame with its depth sensor's image: `depth_mm`, the depth
    /// stream's `width × height` z-depths in units of its `scale_m` (0 = no
    /// measurement), as `depth/NNNNNN.png` (16-bit grey); then as
    /// [`RecordingWriter::write`]. Errors when the header has no depth
    /// stream or the image is not of its size.
    pub fn write_with_depth(
        &mut self,
        mut frame: Frame,
        rgb: &RgbImage,
        depth_mm: &[u16],
    ) -> Result<()> {
        let Some(stream) = self.header.depth else {
            return Err(Error::invalid(
                "depth",
                "the recording's header has no depth stream",
            ));
        };
        let (w, h) = (stream.camera.width, stream.camera.height);
        if depth_mm.len() != (w * h) as usize {
            return Err(Error::invalid(
                "depth",
                format!("{} values for a {w} x {h} depth stream", depth_mm.len()),
            ));
        }
        let name = format!("depth/{:06}.png", self.next_index);
        // The frame is checked before its depth image is written.
        frame.depth = Some(name.clone());
        self.check(&mut frame, rgb)?;
        let path = self.dir.join(&name);
        std::fs::create_dir_all(self.dir.join("depth")).map_err(|e| Error::io(&self.dir, e))?;
        let file = std::fs::File::create(&path).map_err(|e| Error::io(&path, e))?;
        // 16-bit samples go to the encoder in native byte order.
        let bytes: Vec<u8> = depth_mm.iter().flat_map(|v| v.to_ne_bytes()).collect();
        image::ImageEncoder::write_image(
            image::codecs::png::PngEncoder::new(BufWriter::new(file)),
            &bytes,
            w,
            h,
            image::ExtendedColorType::L16,
        )
        .map_err(|e| Error::io(&path, std::io::Error::other(e)))?;
        frame.depth = Some(name);
        self.write(frame, rgb)
    }

    /// Appends a frame: encodes `rgb` (of the header's size) into
    /// `frames/NNNNNN.jpg|png` and writes its record. `frame.index` and
    /// `frame.image` are filled in here.
    pub fn write(&mut self, mut frame: Frame, rgb: &RgbImage) -> Result<()> {
        self.check(&mut frame, rgb)?;
        let path = self.dir.join(&frame.image);
        let file = std::fs::File::create(&path).map_err(|e| Error::io(&path, e))?;
        let mut w = BufWriter::new(file);
        let enc_err = |e: image::ImageError| Error::io(&path, std::io::Error::other(e));
        match self.format {
            ImageFormat::Jpeg(q) => {
                let enc =
                    image::codecs::jpeg::JpegEncoder::new_with_quality(&mut w, q.clamp(1, 100));
                image::ImageEncoder::write_image(
                    enc,
                    &rgb.data,
                    rgb.width,
                    rgb.height,
                    image::ExtendedColorType::Rgb8,
                )
                .map_err(enc_err)?;
            }
            ImageFormat::Png => {
                let enc = image::codecs::png::PngEncoder::new(&mut w);
                image::ImageEncoder::write_image(
                    enc,
                    &rgb.data,
                    rgb.width,
                    rgb.height,
                    image::ExtendedColorType::Rgb8,
                )
                .map_err(enc_err)?;
            }
        }
        w.flush().map_err(|e| Error::io(&path, e))?;
        let line = serde_json::to_string(&frame).expect("frame serialises");
        let fp = self.dir.join("frames.jsonl");
        writeln!(self.frames, "{line}").map_err(|e| Error::io(&fp, e))?;
        self.last_t = Some(frame.t);
        self.next_index += 1;
        Ok(())
    }

    /// Appends what an app pushed to a localizer: the camera image (any
    /// pixel format, of the header's size), the IMU's gravity in its camera
    /// frame and the tracker's absolute pose. Refused input (naming the
    /// argument) writes nothing.
    pub fn push(
        &mut self,
        timestamp_s: f64,
        image: &crate::camera::ImageView,
        gravity: [f64; 3],
        world_from_camera: &VioPose,
    ) -> Result<()> {
        world_from_camera.check()?;
        self.check_image(image)?;
        let frame = Frame::pushed(timestamp_s, gravity, world_from_camera);
        self.write(frame, &image.to_rgb())
    }

    /// [`RecordingWriter::push`] with the depth image the same camera took
    /// with the photograph (`depth`, of `depth_camera`'s size: ARKit's
    /// `sceneDepth`, ARCore's Depth API), stored as 16-bit millimetres
    /// (nearer than 1 mm, beyond 65.535 m or no measurement: 0). The first
    /// frame's depth image starts the recording's depth stream; a recording
    /// whose first frame had none, or a depth image of other intrinsics than
    /// the first's, is refused (naming `depth`), as is everything
    /// [`RecordingWriter::push`] refuses; refused input writes nothing.
    pub fn push_with_depth(
        &mut self,
        timestamp_s: f64,
        image: &crate::camera::ImageView,
        depth: &crate::depth::DepthImage,
        depth_camera: &Intrinsics,
        gravity: [f64; 3],
        world_from_camera: &VioPose,
    ) -> Result<()> {
        world_from_camera.check()?;
        self.check_image(image)?;
        let frame = Frame::pushed(timestamp_s, gravity, world_from_camera);
        let rgb = image.to_rgb();
        // As `write_with_depth` will check it, before the header changes.
        self.check(
            &mut Frame {
                depth: Some("depth/next.png".into()),
                ..frame.clone()
            },
            &rgb,
        )?;
        depth_camera
            .validate()
            .map_err(|m| Error::invalid("depth_camera", m))?;
        let (w, h) = (depth.width(), depth.height());
        if (w, h) != (depth_camera.width, depth_camera.height) {
            return Err(Error::invalid(
                "depth",
                format!(
                    "{w} x {h}, its intrinsics are for {} x {}",
                    depth_camera.width, depth_camera.height
                ),
            ));
        }
        match &self.header.depth {
            Some(s) if s.scale_m != 1e-3 => {
                return Err(Error::invalid(
                    "depth",
                    format!(
                        "the recording's depth stream is in units of {} m, not millimetres",
                        s.scale_m
                    ),
                ))
            }
            Some(s) if s.camera != *depth_camera => {
                return Err(Error::invalid(
                    "depth",
                    "the depth images' intrinsics changed during the recording",
                ))
            }
            Some(_) => {}
            None if self.next_index > 0 => {
                return Err(Error::invalid(
                    "depth",
                    "the recording's first frame had no depth image: start a new recording",
                ))
            }
            None => {
                let mut header = self.header.clone();
                header.depth = Some(DepthStream {
                    camera: *depth_camera,
                    scale_m: 1e-3,
                });
                let hp = self.dir.join("session.json");
                let text = serde_json::to_string_pretty(&header).expect("header serialises");
                std::fs::write(&hp, text + "\n").map_err(|e| Error::io(&hp, e))?;
                self.header = header;
            }
        }
        let mut mm = Vec::with_capacity((w * h) as usize);
        for v in 0..h as usize {
            mm.extend((0..w as usize).map(|u| match depth.at(u, v) {
                Some(z) if z * 1e3 < 65_535.5 => (z * 1e3).round() as u16,
                _ => 0,
            }));
        }
        self.write_with_depth(frame, &rgb, &mm)
    }

    /// Checks `frame` and `rgb` as the next frame before anything is
    /// written (the image's size, the record, the timestamp after the last
    /// one), filling in its index and image name.
    fn check(&self, frame: &mut Frame, rgb: &RgbImage) -> Result<()> {
        let cam = &self.header.camera;
        if (rgb.width, rgb.height) != (cam.width, cam.height)
            || rgb.data.len() != (rgb.width * rgb.height * 3) as usize
        {
            return Err(Error::invalid(
                "rgb",
                format!("expected a {} x {} RGB8 image", cam.width, cam.height),
            ));
        }
        frame.index = self.next_index;
        let ext = match self.format {
            ImageFormat::Jpeg(_) => "jpg",
            ImageFormat::Png => "png",
        };
        frame.image = format!("frames/{:06}.{ext}", frame.index);
        frame.validate().map_err(|m| Error::invalid("frame", m))?;
        if let Some(t0) = self.last_t {
            if frame.t <= t0 {
                return Err(Error::invalid(
                    "frame",
                    format!("timestamp {} is not after {t0}", frame.t),
                ));
            }
        }
        Ok(())
    }

    /// Refuses an image that is not of the header camera's size.
    fn check_image(&self, image: &crate::camera::ImageView) -> Result<()> {
        let cam = &self.header.camera;
        if (image.width(), image.height()) != (cam.width, cam.height) {
            return Err(Error::invalid(
                "image",
                format!(
                    "{} x {}, the recording's camera is {} x {}",
                    image.width(),
                    image.height(),
                    cam.width,
                    cam.height
                ),
            ));
        }
        Ok(())
    }

    /// Frames written so far.
    pub fn len(&self) -> u64 {
        self.next_index
    }

    /// Whether no frame was written yet.
    pub fn is_empty(&self) -> bool {
        self.next_index == 0
    }

    /// Flushes `frames.jsonl`.
    pub fn finish(mut self) -> Result<()> {
        let fp = self.dir.join("frames.jsonl");
        self.frames.flush().map_err(|e| Error::io(&fp, e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cam() -> Intrinsics {
        Intrinsics {
            fx: 60.0,
            fy: 60.0,
            cx: 39.5,
            cy: 29.5,
            width: 80,
            height: 60,
        }
    }

    /// A quaternion for a rotation of `a` radians about the world y axis (up).
    fn yaw_q(a: f64) -> [f64; 4] {
        [0.0, (a / 2.0).sin(), 0.0, (a / 2.0).cos()]
    }

    fn frame(t: f64, p: [f64; 3], yaw: f64) -> Frame {
        Frame {
            index: 0,
            t,
            image: String::new(),
            gravity: [0.0, 9.81, 0.0],
            vio: VioPose { p, q: yaw_q(yaw) },
            truth: Some(Pose2::new(1.0, 2.0, 0.5)),
            labels: None,
            depth: None,
        }
    }

    fn img(seed: u8) -> RgbImage {
        let data = (0..80 * 60 * 3)
            .map(|k| (k as u8).wrapping_mul(seed))
            .collect();
        RgbImage {
            width: 80,
            height: 60,
            data,
        }
    }

    #[test]
    fn round_trip() {
        let dir = tempfile::tempdir().unwrap();
        let mut h = Header::new(cam());
        h.floorplan = Some("map/small.yaml".into());
        let mut w = RecordingWriter::create(dir.path(), &h, ImageFormat::Png).unwrap();
        for k in 0..5 {
            w.write(
                frame(k as f64 * 0.1, [k as f64, 1.5, 0.0], 0.1 * k as f64),
                &img(k as u8 + 1),
            )
            .unwrap();
        }
        w.finish().unwrap();
        let r = Recording::open(dir.path()).unwrap();
        assert_eq!(r.header(), &h);
        let frames: Vec<Frame> = r.frames().unwrap().collect::<Result<_>>().unwrap();
        assert_eq!(frames.len(), 5);
        for (k, f) in frames.iter().enumerate() {
            assert_eq!(f.index, k as u64);
            assert_eq!(
                r.load_image(f).unwrap(),
                img(k as u8 + 1),
                "PNG is lossless"
            );
        }
    }

    /// `push_with_depth` (what an app's session recorder writes): the first
    /// frame's depth image starts the depth stream, metres become
    /// millimetres (no measurement and what 16 bits cannot hold: 0); a depth
    /// image of other intrinsics, or after a first frame without one, is
    /// refused by name and writes nothing.
    #[test]
    fn pushed_depth_images_start_the_depth_stream() {
        let dir = tempfile::tempdir().unwrap();
        let h = Header::new(cam());
        let dk = Intrinsics {
            width: 40,
            height: 30,
            ..cam().scaled(0.5)
        };
        let mut metres: Vec<f32> = (0..40 * 30).map(|i| 0.5 + (i % 97) as f32 * 0.05).collect();
        (metres[0], metres[1], metres[2]) = (f32::NAN, -1.0, 70.0);
        let depth = crate::depth::DepthImage::metres(&metres, 40, 30).unwrap();
        let rgb = img(1);
        let view =
            crate::camera::ImageView::new(&rgb.data, 80, 60, 240, crate::camera::PixelFormat::Rgb8)
                .unwrap();
        let pose = VioPose {
            p: [0.0, 1.5, 0.0],
            q: yaw_q(0.0),
        };
        let g = [0.0, 9.81, 0.0];
        let mut w = RecordingWriter::create(dir.path(), &h, ImageFormat::Png).unwrap();
        let wrong = Intrinsics { width: 41, ..dk };
        let e = w
            .push_with_depth(0.0, &view, &depth, &wrong, g, &pose)
            .unwrap_err();
        assert!(e.to_string().contains("depth"), "{e}");
        w.push_with_depth(0.0, &view, &depth, &dk, g, &pose)
            .unwrap();
        let other = Intrinsics { fx: 31.0, ..dk };
        let e = w
            .push_with_depth(0.1, &view, &depth, &other, g, &pose)
            .unwrap_err();
        assert!(e.to_string().contains("intrinsics changed"), "{e}");
        w.push(0.2, &view, g, &pose).unwrap();
        // A timestamp that does not come after the last: nothing written.
        let e = w
            .push_with_depth(0.2, &view, &depth, &dk, g, &pose)
            .unwrap_err();
        assert!(e.to_string().contains("timestamp"), "{e}");
        let depth_files = |d: &Path| std::fs::read_dir(d.join("depth")).map_or(0, |r| r.count());
        assert_eq!(depth_files(dir.path()), 1);
        // With a confidence plane: the pixels it drops are stored as none.
        let conf: Vec<u8> = (0..40 * 30).map(|i| u8::from(i >= 10)).collect();
        let sure = depth.with_confidence(&conf, 40, 1).unwrap();
        w.push_with_depth(0.3, &view, &sure, &dk, g, &pose).unwrap();
        assert_eq!(w.len(), 3);
        assert_eq!(depth_files(dir.path()), 2);
        w.finish().unwrap();
        let r = Recording::open(dir.path()).unwrap();
        assert_eq!(r.header().depth.unwrap().camera, dk);
        let frames: Vec<Frame> = r.frames().unwrap().collect::<Result<_>>().unwrap();
        assert!(r.load_depth(&frames[1]).unwrap().is_none());
        for (f, none) in [(&frames[0], 3), (&frames[2], 10)] {
            let d = r.load_depth(f).unwrap().unwrap();
            assert!(
                d.metres[..none].iter().all(|m| m.is_nan()),
                "{:?}",
                &d.metres[..none]
            );
            for (a, b) in d.metres[none..].iter().zip(&metres[none..]) {
                assert!((a - b).abs() <= 5e-4, "{a} for {b}");
            }
        }
        // A recording whose first frame had no depth image takes none later.
        let dir = tempfile::tempdir().unwrap();
        let mut w = RecordingWriter::create(dir.path(), &h, ImageFormat::Png).unwrap();
        w.push(0.0, &view, g, &pose).unwrap();
        let e = w
            .push_with_depth(0.1, &view, &depth, &dk, g, &pose)
            .unwrap_err();
        assert!(e.to_string().contains("first frame had no depth"), "{e}");
        assert_eq!(w.len(), 1);
        assert_eq!(depth_files(dir.path()), 0);
        // A first frame refused (NaN gravity) leaves the header as it was.
        let dir = tempfile::tempdir().unwrap();
        let mut w = RecordingWriter::create(dir.path(), &h, ImageFormat::Png).unwrap();
        let bad = [f64::NAN, 9.81, 0.0];
        assert!(w
            .push_with_depth(0.0, &view, &depth, &dk, bad, &pose)
            .is_err());
        w.finish().unwrap();
        assert!(Recording::open(dir.path())
            .unwrap()
            .header()
            .depth
            .is_none());
        assert_eq!(depth_files(dir.path()), 0);
    }

    #[test]
    fn depth_images_round_trip_and_bad_ones_name_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let mut h = Header::new(cam());
        let dk = Intrinsics {
            width: 40,
            height: 30,
            ..cam().scaled(0.5)
        };
        h.depth = Some(DepthStream {
            camera: dk,
            scale_m: 1e-3,
        });
        let mm: Vec<u16> = (0..40 * 30).map(|i| (i * 7 % 5000) as u16).collect();
        let mut w = RecordingWriter::create(dir.path(), &h, ImageFormat::Png).unwrap();
        w.write_with_depth(frame(0.0, [0.0, 1.5, 0.0], 0.0), &img(1), &mm)
            .unwrap();
        w.write(frame(0.1, [0.1, 1.5, 0.0], 0.0), &img(2)).unwrap();
        let e = w
            .write_with_depth(frame(0.2, [0.2, 1.5, 0.0], 0.0), &img(3), &mm[..10])
            .unwrap_err();
        assert!(e.to_string().contains("depth"), "{e}");
        w.finish().unwrap();
        let r = Recording::open(dir.path()).unwrap();
        assert_eq!(r.header(), &h);
        let frames: Vec<Frame> = r.frames().unwrap().collect::<Result<_>>().unwrap();
        let d = r.load_depth(&frames[0]).unwrap().unwrap();
        assert_eq!((d.width, d.height), (40, 30));
        for (m, v) in d.metres.iter().zip(&mm) {
            if *v == 0 {
                assert!(m.is_nan());
            } else {
                assert!((m - *v as f32 * 1e-3).abs() < 1e-6, "{m} for {v}");
            }
        }
        assert!(r.load_depth(&frames[1]).unwrap().is_none());
        // An 8-bit image where a depth image belongs.
        let path = dir.path().join(frames[0].depth.as_ref().unwrap());
        image::GrayImage::new(40, 30).save(&path).unwrap();
        let e = r.load_depth(&frames[0]).unwrap_err();
        assert!(
            e.to_string().contains("16-bit") && e.to_string().contains("depth/000000.png"),
            "{e}"
        );
        // A header without a depth stream.
        let mut plain = h.clone();
        plain.depth = None;
        let text = serde_json::to_string(&plain).unwrap();
        std::fs::write(dir.path().join("session.json"), text).unwrap();
        let e = Recording::open(dir.path())
            .unwrap()
            .load_depth(&frames[0])
            .unwrap_err();
        assert!(e.to_string().contains("no `depth` stream"), "{e}");
        // Paths outside the recording are refused when the frame is read.
        let mut f = frames[0].clone();
        f.depth = Some("../x.png".into());
        assert!(f.validate().unwrap_err().contains("depth"));
    }

    #[test]
    fn vio_reduces_to_planar_motion() {
        // Camera looking along −z (world), i.e. heading +y of the planar frame.
        let a = VioPose {
            p: [0.0, 1.4, 0.0],
            q: yaw_q(0.0),
        };
        let pa = a.planar().unwrap();
        assert!((pa.yaw - std::f64::consts::FRAC_PI_2).abs() < 1e-9);
        // One metre forward (−z) and a 30° turn to the left (CCW seen from above).
        let b = VioPose {
            p: [0.0, 1.4, -1.0],
            q: yaw_q(30f64.to_radians()),
        };
        let m = b.motion_since(&a).unwrap();
        assert!(
            (m.forward - 1.0).abs() < 1e-9 && m.left.abs() < 1e-9,
            "{m:?}"
        );
        assert!((m.yaw - 30f64.to_radians()).abs() < 1e-9, "{m:?}");
        // Looking straight down has no heading.
        let down = VioPose {
            p: [0.0; 3],
            q: [-(0.5f64).sqrt(), 0.0, 0.0, (0.5f64).sqrt()],
        };
        assert!(down.planar().is_none());
    }

    fn write_session(dir: &Path, lines: &[String]) {
        std::fs::create_dir_all(dir.join("frames")).unwrap();
        std::fs::write(
            dir.join("session.json"),
            serde_json::to_string(&Header::new(cam())).unwrap(),
        )
        .unwrap();
        std::fs::write(dir.join("frames.jsonl"), lines.join("\n")).unwrap();
    }

    fn line(f: &Frame) -> String {
        serde_json::to_string(f).unwrap()
    }

    fn first_error(dir: &Path) -> String {
        let r = Recording::open(dir).unwrap();
        let e = r.frames().unwrap().find_map(|f| f.err()).expect("an error");
        e.to_string()
    }

    #[test]
    fn corrupt_recordings_name_file_and_frame() {
        let dir = tempfile::tempdir().unwrap();
        let mut a = frame(0.0, [0.0; 3], 0.0);
        a.image = "frames/000000.png".into();
        let mut b = frame(0.1, [0.0; 3], 0.0);
        b.index = 1;
        b.image = "frames/000001.png".into();

        // Non-monotonic timestamps.
        let mut b2 = b.clone();
        b2.t = 0.0;
        write_session(dir.path(), &[line(&a), line(&b2)]);
        let e = first_error(dir.path());
        assert!(
            e.contains("frames.jsonl") && e.contains("frame 1") && e.contains("timestamp"),
            "{e}"
        );

        // Non-unit quaternion.
        let mut b3 = b.clone();
        b3.vio.q = [0.0, 0.0, 0.0, 2.0];
        write_session(dir.path(), &[line(&a), line(&b3)]);
        let e = first_error(dir.path());
        assert!(
            e.contains("frame 1") && e.contains("unit quaternion"),
            "{e}"
        );

        // NaN (JSON has no NaN: written as null, rejected by the parser).
        let nan = line(&b).replace("9.81", "null");
        write_session(dir.path(), &[line(&a), nan]);
        assert!(first_error(dir.path()).contains("frame 1"));
        let mut b4 = b.clone();
        b4.gravity = [0.0, 0.0, 0.0];
        write_session(dir.path(), &[line(&a), line(&b4)]);
        assert!(first_error(dir.path()).contains("gravity is zero"));

        // Missing and undecodable frames.
        write_session(dir.path(), &[line(&a), line(&b)]);
        let r = Recording::open(dir.path()).unwrap();
        let frames: Vec<Frame> = r.frames().unwrap().collect::<Result<_>>().unwrap();
        let e = r.load_image(&frames[0]).unwrap_err().to_string();
        assert!(e.contains("000000.png") && e.contains("frame 0"), "{e}");
        std::fs::write(dir.path().join("frames/000001.png"), b"garbage").unwrap();
        let e = r.load_image(&frames[1]).unwrap_err().to_string();
        assert!(
            e.contains("000001.png") && e.contains("frame 1") && e.contains("decode"),
            "{e}"
        );

        // Unknown schema version.
        let mut h = serde_json::to_value(Header::new(cam())).unwrap();
        h["version"] = 7.into();
        std::fs::write(dir.path().join("session.json"), h.to_string()).unwrap();
        let e = Recording::open(dir.path()).unwrap_err().to_string();
        assert!(e.contains("session.json") && e.contains("version 7"), "{e}");
    }
}
