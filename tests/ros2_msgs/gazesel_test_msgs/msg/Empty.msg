# A test-only message without fields (rosidl gives it one uint8 member).
