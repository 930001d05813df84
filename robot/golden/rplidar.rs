// Golden byte strings of the RPLidar S3's serial protocol, worked out from SLAMTEC's protocol
// tables outside both implementations. The driver's tests (swarm-robot) and the fake S3's tests
// (swarm-sim) check them; each includes this file.

/// A dense capsule at 90°, new scan, distances 250, 350, … 4150 mm.
const DENSE_90: &str = "ae5c8096fa005e01c20126028a02ee025203b6031a047e04e2044605aa050e067206d6063a079e0702086608ca082e099209f6095a0abe0a220b860bea0b4e0cb20c160d7a0dde0d420ea60e0a0f6e0fd20f3610";
/// A legacy express capsule at 123.5°, distances 1000, 1037, … 2147 mm, no compensation.
const EXPRESS_123_5: &str = "a05de01ea00f341000c8105c1100f0118412001813ac13004014d414006815fc15009016241700b8174c1800e018741900081a9c1a00301bc41b00581cec1c00801d141e00a81e3c1f00d01f642000f8208c2100";
/// GET_HEALTH's answer: descriptor (3 bytes, single, type 0x06), status good, no error.
const HEALTH_GOOD: [u8; 10] = [0xA5, 0x5A, 0x03, 0x00, 0x00, 0x00, 0x06, 0x00, 0x00, 0x00];
/// EXPRESS_SCAN in mode 0: start, command, size 5, payload, checksum (XOR of all before it).
const EXPRESS_SCAN_MODE_0: [u8; 9] = [0xA5, 0x82, 0x05, 0x00, 0x00, 0x00, 0x00, 0x00, 0x22];

/// The bytes a string of hex digits stands for.
fn hex(text: &str) -> Vec<u8> {
    (0..text.len()).step_by(2).map(|i| u8::from_str_radix(&text[i..i + 2], 16).expect("hex")).collect()
}
