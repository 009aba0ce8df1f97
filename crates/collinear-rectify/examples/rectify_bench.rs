//! Driver for bench/rectify_vs_opencv.py: builds a new camera, an undistortion map and a
//! resampled image for an OpenCV camera (4/5/8/12/14 coefficients), and prints a JSON line
//! with the new camera and the fastest (and, for the map, median) times.
//!
//! ```text
//! cargo run --release -p collinear-rectify --example rectify_bench -- \
//!     --params fx,fy,cx,cy,k1,k2,p1,p2,k3 --size 640x480 --alpha 0.5 [--samples 9] \
//!     [--map-out map.f32] [--image in.png --image-out out.png] [--repeat 20]
//! ... --params LEFT --right RIGHT --rig r1,r2,r3,t1,t2,t3 --alpha A     # stereo_rectify
//! ```
//!
//! The map file is row-major little-endian f32 pairs (u, v) of the source pixel, NaN where
//! invalid.

use std::time::Instant;

use collinear_camera::{Camera, ImageSize, LensModel, OpenCvTerms};
use collinear_rectify::{
    optimal_new_camera_with, remap, stereo_rectify, NewCameraOptions, UndistortMap,
};

type Error = Box<dyn std::error::Error>;

struct Args {
    params: Vec<f64>,
    size: ImageSize,
    alpha: f64,
    samples: Option<usize>,
    map_out: Option<String>,
    image: Option<String>,
    image_out: Option<String>,
    repeat: usize,
    /// Right camera parameters and `r1,r2,r3,t1,t2,t3` of right_from_left: stereo mode.
    stereo: Option<(Vec<f64>, Vec<f64>)>,
}

fn parse() -> Result<Args, Error> {
    let mut a = Args {
        params: Vec::new(),
        size: ImageSize {
            width: 640,
            height: 480,
        },
        alpha: 0.0,
        samples: None,
        map_out: None,
        image: None,
        image_out: None,
        repeat: 10,
        stereo: None,
    };
    let floats = |v: &str| -> Result<Vec<f64>, Error> {
        Ok(v.split(',').map(str::parse).collect::<Result<_, _>>()?)
    };
    let mut right: Option<Vec<f64>> = None;
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let value = it.next().ok_or(format!("{flag} needs a value"))?;
        match flag.as_str() {
            "--params" => a.params = floats(&value)?,
            "--right" => right = Some(floats(&value)?),
            "--rig" => {
                let rig = floats(&value)?;
                a.stereo = Some((right.clone().ok_or("--right before --rig")?, rig));
            }
            "--size" => {
                let (w, h) = value.split_once('x').ok_or("--size WxH")?;
                a.size = ImageSize {
                    width: w.parse()?,
                    height: h.parse()?,
                };
            }
            "--alpha" => a.alpha = value.parse()?,
            "--samples" => a.samples = Some(value.parse()?),
            "--map-out" => a.map_out = Some(value),
            "--image" => a.image = Some(value),
            "--image-out" => a.image_out = Some(value),
            "--repeat" => a.repeat = value.parse::<usize>()?.max(1),
            _ => return Err(format!("unknown flag {flag}").into()),
        }
    }
    Ok(a)
}

/// CPU time of the whole process in seconds (all threads): on a loaded machine this measures
/// the work done, where wall time also counts the waits for a core.
fn cpu_seconds() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec into the valid pointer it is given.
    let rc = unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
    if rc != 0 {
        return f64::NAN;
    }
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

/// Fastest and median of a set of timings, in ms.
struct Times {
    wall: f64,
    cpu: f64,
    wall_median: f64,
    cpu_median: f64,
}

/// Runs `f` `repeat` times; returns the last result and the fastest and median wall and CPU
/// times.
fn timed<T>(repeat: usize, mut f: impl FnMut() -> Result<T, Error>) -> Result<(T, Times), Error> {
    let (mut wall, mut cpu) = (Vec::new(), Vec::new());
    let mut last = None;
    for _ in 0..repeat {
        let (t, c) = (Instant::now(), cpu_seconds());
        last = Some(f()?);
        wall.push(t.elapsed().as_secs_f64());
        cpu.push(cpu_seconds() - c);
    }
    let out = last.ok_or("--repeat must be at least 1")?;
    let times = Times {
        wall_median: median_ms(&mut wall),
        cpu_median: median_ms(&mut cpu),
        wall: best_ms(wall),
        cpu: best_ms(cpu),
    };
    Ok((out, times))
}

/// Median in ms (the mean of the middle two for an even count).
fn median_ms(times: &mut [f64]) -> f64 {
    times.sort_by(f64::total_cmp);
    let n = times.len();
    if n == 0 {
        return f64::NAN;
    }
    0.5 * (times[(n - 1) / 2] + times[n / 2]) * 1e3
}

/// Fastest run in ms: on a shared machine the minimum is least disturbed by other processes.
fn best_ms(times: Vec<f64>) -> f64 {
    times.into_iter().fold(f64::INFINITY, f64::min) * 1e3
}

fn opencv_camera(params: &[f64], size: ImageSize) -> Result<Camera, Error> {
    let terms = OpenCvTerms::from_num_coeffs(params.len().saturating_sub(4))
        .ok_or("camera parameters: 4 + 4/5/8/12/14 values")?;
    Ok(Camera::new(
        LensModel::OpenCv(terms),
        params.to_vec(),
        size,
    )?)
}

/// Prints the stereo rectification as JSON: R1, R2 row-major, both new cameras, and the
/// number of invalid pixels of each map.
fn stereo(args: &Args, right: &[f64], rig: &[f64]) -> Result<(), Error> {
    let left = opencv_camera(&args.params, args.size)?;
    let right = opencv_camera(right, args.size)?;
    let [r1, r2, r3, t1, t2, t3] = rig else {
        return Err("--rig takes r1,r2,r3,t1,t2,t3".into());
    };
    let right_from_left = collinear_geom::Rigid3::from_angle_axis(
        &nalgebra::Vector3::new(*r1, *r2, *r3),
        &nalgebra::Vector3::new(*t1, *t2, *t3),
    );
    let s = stereo_rectify(&left, &right, &right_from_left, args.alpha)?;
    let rows = |m: &nalgebra::Matrix3<f64>| m.transpose().as_slice().to_vec();
    let invalid_l = UndistortMap::new(&left, &s.left_camera, Some(&s.left_rect_from_left))?;
    let invalid_r = UndistortMap::new(&right, &s.right_camera, Some(&s.right_rect_from_right))?;
    println!(
        "{{\"r1\": {:?}, \"r2\": {:?}, \"left\": {:?}, \"right\": {:?}, \"invalid\": [{}, {}]}}",
        rows(&s.left_rect_from_left),
        rows(&s.right_rect_from_right),
        s.left_camera.params,
        s.right_camera.params,
        invalid_l.num_invalid(),
        invalid_r.num_invalid()
    );
    Ok(())
}

fn main() -> Result<(), Error> {
    let args = parse()?;
    if let Some((right, rig)) = &args.stereo {
        return stereo(&args, right, rig);
    }
    let cam = opencv_camera(&args.params, args.size)?;
    let options = NewCameraOptions {
        rectified_from_distorted: None,
        samples_per_edge: args.samples,
    };
    let t = Instant::now();
    let new = optimal_new_camera_with(&cam, args.alpha, args.size, &options)?;
    let new_camera_ms = t.elapsed().as_secs_f64() * 1e3;
    let (map, map_t) = timed(args.repeat, || Ok(UndistortMap::new(&cam, &new, None)?))?;
    if let Some(path) = &args.map_out {
        let bytes: Vec<u8> = map
            .as_slice()
            .iter()
            .flat_map(|e| e.iter().flat_map(|v| v.to_le_bytes()))
            .collect();
        std::fs::write(path, bytes)?;
    }
    let (mut remap_ms, mut remap_cpu_ms) = (f64::NAN, f64::NAN);
    if let Some(path) = &args.image {
        let img = image::open(path)?;
        let (out, t) = timed(args.repeat, || Ok(remap(&img, &map)?))?;
        (remap_ms, remap_cpu_ms) = (t.wall, t.cpu);
        if let Some(out_path) = &args.image_out {
            out.save(out_path)?;
        }
    }
    println!(
        "{{\"new_camera\": {:?}, \"new_camera_ms\": {new_camera_ms}, \"map_ms\": {}, \
         \"map_cpu_ms\": {}, \"map_median_ms\": {}, \"map_cpu_median_ms\": {}, \
         \"remap_ms\": {remap_ms}, \"remap_cpu_ms\": {remap_cpu_ms}, \"invalid\": {}, \
         \"threads\": {}}}",
        new.params,
        map_t.wall,
        map_t.cpu,
        map_t.wall_median,
        map_t.cpu_median,
        map.num_invalid(),
        rayon::current_num_threads()
    );
    Ok(())
}
