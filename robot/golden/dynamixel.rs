// Golden byte strings of Dynamixel protocol 1.0, worked out by hand from the AX-12W e-manual's
// packet tables, outside both implementations. The driver's tests (swarm-robot) and the fake
// servo's tests (swarm-sim) check them; each includes this file.

/// PING of servo 1.
const PING_1: [u8; 6] = [0xFF, 0xFF, 0x01, 0x02, 0x01, 0xFB];
/// Its answer: no error.
const PING_1_ANSWER: [u8; 6] = [0xFF, 0xFF, 0x01, 0x02, 0x00, 0xFC];
/// READ_DATA of servo 1: present position (0x24), two bytes.
const READ_POSITION_1: [u8; 8] = [0xFF, 0xFF, 0x01, 0x04, 0x02, 0x24, 0x02, 0xD2];
/// Its answer for position 0x0200.
const POSITION_0X200_ANSWER: [u8; 8] = [0xFF, 0xFF, 0x01, 0x04, 0x00, 0x00, 0x02, 0xF8];
/// WRITE_DATA to servo 1: moving speed (0x20) 0x052C, 300 clockwise.
const WRITE_SPEED_1: [u8; 9] = [0xFF, 0xFF, 0x01, 0x05, 0x03, 0x20, 0x2C, 0x05, 0xA5];
