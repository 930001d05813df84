//! `overhead-cam calibrate`: camera intrinsics from a folder of ChArUco images.

use std::path::PathBuf;

use anyhow::{bail, Context, Result};
use overhead_cam::calibration::{calibrate_charuco, write_calibration, CharucoBoard};
use overhead_cam::detect::FamilySpec;

/// Options of `calibrate`.
#[derive(Debug, clap::Args)]
pub struct CalibrateArgs {
    /// Folder of ChArUco views (.png, .jpg, .jpeg, .bmp, .pgm), read in name order.
    folder: PathBuf,
    /// Squares along the board's x.
    #[arg(long, default_value_t = 5)]
    squares_x: u32,
    /// Squares along the board's y.
    #[arg(long, default_value_t = 7)]
    squares_y: u32,
    /// Side of a square, metres.
    #[arg(long, default_value_t = 0.04)]
    square_m: f64,
    /// Side of a marker, metres.
    #[arg(long, default_value_t = 0.02)]
    marker_m: f64,
    /// The markers' ArUco dictionary (an OpenCV name or aruco:FILE.yml).
    #[arg(long, default_value = "aruco:DICT_6X6_250")]
    dictionary: String,
    /// Where to write the calibration (OpenCV YAML).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Print the result as one JSON line.
    #[arg(long)]
    json: bool,
}

/// The image files of a folder in name order.
pub fn images_in(folder: &std::path::Path) -> Result<Vec<PathBuf>> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(folder)
        .with_context(|| format!("reading {}", folder.display()))?
        .filter_map(|entry| entry.ok().map(|e| e.path()))
        .filter(|p| {
            p.extension().and_then(|e| e.to_str()).is_some_and(|e| {
                matches!(e.to_ascii_lowercase().as_str(), "png" | "jpg" | "jpeg" | "bmp" | "pgm" | "tif" | "tiff")
            })
        })
        .collect();
    files.sort();
    Ok(files)
}

pub fn run(args: &CalibrateArgs) -> Result<()> {
    let dictionary: FamilySpec = if args.dictionary.starts_with("aruco:") {
        args.dictionary.parse()?
    } else {
        format!("aruco:{}", args.dictionary).parse()?
    };
    if matches!(dictionary, FamilySpec::AprilTag(_)) {
        bail!("a ChArUco board carries ArUco markers: --dictionary must name an ArUco dictionary");
    }
    let board = CharucoBoard {
        squares_x: args.squares_x,
        squares_y: args.squares_y,
        square_m: args.square_m,
        marker_m: args.marker_m,
        dictionary,
    };
    let files = images_in(&args.folder)?;
    if files.is_empty() {
        bail!("no images in {}", args.folder.display());
    }
    let views = files.iter().map(|f| overhead_cam::cv::read_gray(f)).collect::<Result<Vec<_>, _>>()?;
    let calibration = calibrate_charuco(&views, &board)?;
    let c = &calibration.camera;
    for (file, corners) in files.iter().zip(&calibration.corners_per_view) {
        tracing::info!(
            "{}: {} ChArUco corners{}",
            file.display(),
            corners,
            if *corners == 0 { " (left out)" } else { "" }
        );
    }
    if let Some(out) = &args.out {
        let info = format!("overhead-cam calibrate from {} views of {}", files.len(), args.folder.display());
        write_calibration(out, c, Some(calibration.rms_px), &info)?;
        tracing::info!("wrote {}", out.display());
    }
    let summary = serde_json::json!({
        "image_width": c.width, "image_height": c.height,
        "fx": c.fx, "fy": c.fy, "cx": c.cx, "cy": c.cy,
        "distortion": c.distortion,
        "rms_px": calibration.rms_px,
        "views": files.len(),
        "views_used": calibration.corners_per_view.iter().filter(|&&n| n > 0).count(),
    });
    if args.json {
        println!("{summary}");
    } else {
        println!(
            "fx {:.2} fy {:.2} cx {:.2} cy {:.2} distortion {:?} rms {:.3} px ({} of {} views)",
            c.fx,
            c.fy,
            c.cx,
            c.cy,
            c.distortion,
            calibration.rms_px,
            summary["views_used"],
            files.len()
        );
    }
    Ok(())
}
