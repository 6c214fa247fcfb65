"""MAVLink numbers used by the adapter (common.xml / ardupilotmega.xml), named once.

Kept as plain integers so that the pure modules (dialect, conversions, safety) need no
pymavlink import; :mod:`deckland.adapters.mavlink.link` checks them against pymavlink's tables
in the tests.
"""

from __future__ import annotations

# --- components, types, autopilots ---------------------------------------------------------
MAV_COMP_ID_AUTOPILOT1 = 1
MAV_COMP_ID_ONBOARD_COMPUTER = 191
MAV_TYPE_GCS = 6
MAV_TYPE_ONBOARD_CONTROLLER = 18
MAV_TYPE_GIMBAL = 26
MAV_TYPE_ADSB = 27
MAV_TYPE_CAMERA = 30
MAV_AUTOPILOT_ARDUPILOTMEGA = 3
MAV_AUTOPILOT_INVALID = 8
MAV_AUTOPILOT_PX4 = 12
MAV_STATE_ACTIVE = 4

# --- HEARTBEAT base_mode flags --------------------------------------------------------------
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128

# --- EXTENDED_SYS_STATE landed_state --------------------------------------------------------
MAV_LANDED_STATE_UNDEFINED = 0
MAV_LANDED_STATE_ON_GROUND = 1
MAV_LANDED_STATE_IN_AIR = 2
MAV_LANDED_STATE_TAKEOFF = 3
MAV_LANDED_STATE_LANDING = 4

# --- message ids ----------------------------------------------------------------------------
MSG_HEARTBEAT = 0
MSG_SYS_STATUS = 1
MSG_SYSTEM_TIME = 2
MSG_ATTITUDE = 30
MSG_LOCAL_POSITION_NED = 32
MSG_GLOBAL_POSITION_INT = 33
MSG_SIM_STATE = 108
MSG_HIL_STATE_QUATERNION = 115
MSG_DISTANCE_SENSOR = 132
MSG_MOUNT_STATUS = 158
MSG_EXTENDED_SYS_STATE = 245
MSG_HOME_POSITION = 242
MSG_GIMBAL_DEVICE_ATTITUDE_STATUS = 285
MSG_ODOMETRY = 331

# --- commands -------------------------------------------------------------------------------
MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_DO_MOUNT_CONTROL = 205
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_CMD_REQUEST_MESSAGE = 512
MAV_CMD_DO_GIMBAL_MANAGER_PITCHYAW = 1000

#: ``param2`` of MAV_CMD_COMPONENT_ARM_DISARM that forces a disarm (in the air or on a deck).
FORCE_DISARM_MAGIC = 21196.0

# --- COMMAND_ACK results --------------------------------------------------------------------
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_TEMPORARILY_REJECTED = 1
MAV_RESULT_DENIED = 2
MAV_RESULT_UNSUPPORTED = 3
MAV_RESULT_FAILED = 4
MAV_RESULT_IN_PROGRESS = 5

# --- frames, masks, sensors, gimbal ---------------------------------------------------------
MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_BODY_NED = 8
MAV_FRAME_BODY_FRD = 12
MAV_FRAME_LOCAL_FRD = 20

#: SET_POSITION_TARGET_LOCAL_NED type mask: ignore position, acceleration and yaw; use the
#: velocity and the yaw rate (1 + 2 + 4 + 64 + 128 + 256 + 1024 = 1479).
TYPE_MASK_VELOCITY_YAW_RATE = 1479

MAV_SENSOR_ROTATION_PITCH_270 = 25
MAV_SENSOR_ROTATION_CUSTOM = 100

GIMBAL_DEVICE_FLAGS_YAW_IN_VEHICLE_FRAME = 32
GIMBAL_MANAGER_FLAGS_ROLL_LOCK = 4
GIMBAL_MANAGER_FLAGS_PITCH_LOCK = 8
MAV_MOUNT_MODE_MAVLINK_TARGETING = 2
