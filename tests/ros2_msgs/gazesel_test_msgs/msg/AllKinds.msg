# A test-only message with every field kind a .msg can spell that cyclonedds also has: tests/
# test_ros2_typehash.py hashes a cyclonedds class of the same fields with gazesel.ros2.typehash and
# compares with rosidl's hash of this file (tests/make_ros2_type_hashes.py).
int8 CONSTANT=7
bool flag
byte octet
char letter
int8 i8
uint8 u8
int16 i16
uint16 u16
int32 i32
uint32 u32
int64 i64
uint64 u64
float32 f32
float64 f64 1.5
string text "default"
string<=10 short_text
float64[3] triple
string[2] pair
string<=5[3] short_names
int32[<=4] few
uint8[] blob
string<=8[<=2] tags
builtin_interfaces/Time[2] stamps
geometry_msgs/Point[<=2] corners
geometry_msgs/Point[] path
std_msgs/Empty nothing
