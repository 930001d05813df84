//! `overhead-cam detect`: markers in image files, one line per image (JSON with `--json`).

use std::path::PathBuf;

use anyhow::{Context, Result};
use overhead_cam::detect::{DetectorConfig, FamilySpec, MarkerDetector};

/// Options of `detect`.
#[derive(Debug, clap::Args)]
pub struct DetectArgs {
    /// Image files (any format OpenCV reads).
    #[arg(required = true)]
    images: Vec<PathBuf>,
    /// tag36h11 (or another AprilTag family), aruco:DICT_6X6_250 (any OpenCV dictionary) or
    /// aruco:FILE.yml (a custom dictionary in OpenCV's format).
    #[arg(long, default_value = "tag36h11")]
    family: String,
    /// Print one JSON object per image: {"image", "detections": [{"family", "id", "corners"}]}.
    #[arg(long)]
    json: bool,
    /// AprilTag quad decimation (1: full resolution).
    #[arg(long, default_value_t = 1.0)]
    decimation: f32,
    /// Library threads.
    #[arg(long, default_value_t = 1)]
    threads: u8,
    /// Turn corner refinement off.
    #[arg(long)]
    no_refine: bool,
}

pub fn run(args: &DetectArgs) -> Result<()> {
    let family: FamilySpec = args.family.parse()?;
    let config = DetectorConfig {
        decimation: args.decimation,
        threads: args.threads,
        refine: !args.no_refine,
        ..DetectorConfig::default()
    };
    let mut detector = MarkerDetector::new(&family, &config)?;
    for path in &args.images {
        let image = overhead_cam::cv::read_gray(path)?;
        let detections = detector.detect(&image).with_context(|| format!("detecting in {}", path.display()))?;
        if args.json {
            let line = serde_json::json!({
                "image": path.display().to_string(),
                "detections": detections.iter().map(|d| {
                    let mut entry = serde_json::json!({ "family": d.family, "id": d.id, "corners": d.corners });
                    if let Some(q) = d.quality {
                        entry["decision_margin"] = serde_json::json!(q);
                    }
                    entry
                }).collect::<Vec<_>>(),
            });
            println!("{line}");
        } else {
            let mut ids: Vec<u32> = detections.iter().map(|d| d.id).collect();
            ids.sort_unstable();
            println!("{}: {} markers of {}: {:?}", path.display(), detections.len(), family, ids);
        }
    }
    Ok(())
}
