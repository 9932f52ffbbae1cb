//! [`Camera`]: a picture of the face, whatever takes it.
//!
//! Two cameras: [`ShellCamera`], a shell command that writes one PNG or JPEG to stdout (the real
//! robot's camera, e.g. `ffmpeg ... -frames:v 1 -f image2pipe -vcodec png -`), and
//! [`TwinCamera`] (feature `sim`), the twin's own render. A camera is handed the face it looks
//! at, because taking a picture is not free of the bus: while the shell command runs, the robot's
//! bus keeps cycling (holding the face where it is, so the devices' bus watchdog sees a live
//! host), and the twin renders its simulation. What each returns is its own
//! [`Camera::Picture`]: the encoded bytes as the command wrote them, or the rendered pixels.

use std::process::{Command as Shell, Stdio};

use crate::bus::FaceBus;
use crate::error::{Result, TwinError};
use crate::safety::Safe;

/// Takes a picture of the face `F`.
pub trait Camera<F: ?Sized> {
    /// What one picture is.
    type Picture;
    /// A picture of the face as it is now.
    fn capture(&mut self, face: &mut F) -> Result<Self::Picture>;
}

/// A picture as a camera encoded it.
#[derive(Clone, Debug, PartialEq)]
pub struct EncodedPicture {
    pub bytes: Vec<u8>,
    /// `"png"` or `"jpeg"`.
    pub format: &'static str,
}

impl EncodedPicture {
    /// Width and height from a PNG header (`None` for a JPEG).
    pub fn png_size_px(&self) -> Option<(u32, u32)> {
        let b = &self.bytes;
        (b.len() > 24 && b.starts_with(b"\x89PNG")).then(|| {
            (
                u32::from_be_bytes([b[16], b[17], b[18], b[19]]),
                u32::from_be_bytes([b[20], b[21], b[22], b[23]]),
            )
        })
    }
}

/// A shell command (`sh -c CMD`) that writes one PNG or JPEG to stdout per call.
#[derive(Clone, Debug)]
pub struct ShellCamera {
    cmd: String,
    hold_dt_secs: f64,
}

impl ShellCamera {
    /// `hold_dt_secs`: the bus's control period while the command runs (wall time).
    pub fn new(cmd: &str, hold_dt_secs: f64) -> Self {
        Self {
            cmd: cmd.to_string(),
            hold_dt_secs,
        }
    }

    /// The shell command.
    pub fn cmd(&self) -> &str {
        &self.cmd
    }

    /// Runs the command once, with no face to hold (e.g. a test picture before any motion).
    pub fn capture_once(&self) -> Result<EncodedPicture> {
        run_shell_camera(&self.cmd)
    }
}

/// While the command runs the bus keeps cycling at the hold period of wall time, the face held
/// where it is. A failed cycle that does not latch the emergency stop is the safety layer's
/// event, not the end of the picture; one that latches it is returned.
impl<B: FaceBus> Camera<Safe<B>> for ShellCamera {
    type Picture = EncodedPicture;

    fn capture(&mut self, safe: &mut Safe<B>) -> Result<EncodedPicture> {
        let c = self.cmd.clone();
        let camera = std::thread::spawn(move || run_shell_camera(&c));
        while !camera.is_finished() {
            safe.keep_alive();
            if let Err(e) = safe.step(self.hold_dt_secs)
                && safe.emergency_stopped().is_some()
            {
                return Err(e);
            }
            std::thread::sleep(std::time::Duration::from_secs_f64(self.hold_dt_secs));
        }
        match camera.join() {
            Ok(r) => r,
            Err(_) => Err(TwinError::CameraPanicked {
                cmd: self.cmd.clone(),
            }),
        }
    }
}

/// Runs `cmd` once; the bytes it wrote and their format.
fn run_shell_camera(cmd: &str) -> Result<EncodedPicture> {
    let out = Shell::new("sh")
        .arg("-c")
        .arg(cmd)
        .stdin(Stdio::null())
        .output()
        .map_err(|source| TwinError::CameraDidNotStart {
            cmd: cmd.to_string(),
            source,
        })?;
    if !out.status.success() {
        return Err(TwinError::CameraFailed {
            cmd: cmd.to_string(),
            status: out.status.to_string(),
            stderr: String::from_utf8_lossy(&out.stderr).trim().to_string(),
        });
    }
    let format = if out.stdout.starts_with(b"\x89PNG") {
        "png"
    } else if out.stdout.starts_with(&[0xFF, 0xD8]) {
        "jpeg"
    } else {
        return Err(TwinError::CameraNotAnImage {
            cmd: cmd.to_string(),
            got_bytes: out.stdout.len(),
        });
    };
    Ok(EncodedPicture {
        bytes: out.stdout,
        format,
    })
}

#[cfg(feature = "sim")]
pub use twin::{Rendered, TwinCamera};

#[cfg(feature = "sim")]
mod twin {
    use facetwin_sim::{CameraModel, RgbImage};

    use super::Camera;
    use crate::error::Result;
    use crate::simulated::SimulatedFace;

    /// The twin's render at a size, with or without depth.
    #[derive(Clone, Copy, Debug, PartialEq)]
    pub struct TwinCamera {
        pub width_px: u32,
        pub height_px: u32,
        /// Also render depth.
        pub depth: bool,
    }

    /// One render: pixels, depth (empty without it) and the pinhole camera that took them.
    #[derive(Clone, Debug)]
    pub struct Rendered {
        pub rgb: RgbImage,
        /// Metres along the view axis, row-major; empty when the camera renders no depth.
        pub depth_m: Vec<f32>,
        pub camera: CameraModel,
    }

    impl TwinCamera {
        /// Colour only, `width_px × height_px`.
        pub fn rgb(width_px: u32, height_px: u32) -> Self {
            Self {
                width_px,
                height_px,
                depth: false,
            }
        }

        /// The pinhole model of this camera on `face` (intrinsics at this size, pose), without
        /// rendering.
        pub fn model<F: SimulatedFace + ?Sized>(&self, face: &F) -> CameraModel {
            face.sim().camera(self.width_px, self.height_px)
        }
    }

    impl<F: SimulatedFace + ?Sized> Camera<F> for TwinCamera {
        type Picture = Rendered;

        fn capture(&mut self, face: &mut F) -> Result<Rendered> {
            let (w, h) = (self.width_px, self.height_px);
            let (rgb, depth_m) = if self.depth {
                face.sim_mut().render(w, h)?
            } else {
                (face.sim_mut().render_rgb(w, h)?, Vec::new())
            };
            Ok(Rendered {
                rgb,
                depth_m,
                camera: self.model(face),
            })
        }
    }
}
