# unique_identifier_msgs/UUID: a 128-bit universally unique identifier (RFC 4122).
uint8[16] uuid
