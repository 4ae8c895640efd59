"""Default topic and service names: one place, so scripts, nodes and tests agree.

Every node takes these as parameters (`*_topic`), so a site can remap them to its
arm driver's names (ros2_control forward-command controllers, CRTK, ...).
"""
IMAGE = "/camera/image_raw"
CAMERA_INFO = "/camera/camera_info"
TOOL_TIP = "/lapcam/tool_tip"
INSTRUMENTS = "/lapcam/instruments"         # lapcam_msgs/InstrumentArray: both tools, with identities
JOINT_STATES = "/joint_states"
VELOCITY_COMMAND = "/velocity_controller/commands"            # std_msgs/Float64MultiArray
POSITION_COMMAND = "/joint_group_position_controller/commands"  # std_msgs/Float64MultiArray
DIRECTION = "/lapcam/direction"              # lapcam_msgs/DirectionCommand from the predictor
VOICE_TEXT = "/lapcam/voice/text"            # std_msgs/String, surgeon commands
VOICE_AUDIO = "/lapcam/voice/audio"          # std_msgs/Int16MultiArray (or UInt8MultiArray) microphone samples
VOICE_ASR = "/lapcam/voice/asr"              # std_msgs/String, JSON: what the recogniser heard and why
VOICE_OVERRIDE = "/lapcam/voice/override"    # lapcam_msgs/DirectionCommand, source=voice
VOICE_HOLD = "/lapcam/voice/hold"            # std_msgs/Bool, latched: true = stop until resume
VOICE_FEEDBACK = "/lapcam/voice/feedback"    # std_msgs/String
ESTOP = "/lapcam/estop"                      # std_msgs/Bool, true latches a stop
ESTOP_RESET = "/lapcam/reset_estop"          # std_srvs/Trigger
CONTROLLER_STATUS = "/lapcam/controller/status"
VIEW_QUALITY = "/lapcam/view_quality"
CLEANING_STATE = "/lapcam/cleaning/state"
CLEANING_REQUEST = "/lapcam/cleaning/request"  # std_msgs/String: start (or, while waiting, confirm) a cleaning
CLEANING_CONFIRM = "/lapcam/cleaning/confirm"  # std_srvs/Trigger: the lens has been cleaned
CLEANING_ACK = "/lapcam/cleaning/acknowledge"  # std_srvs/Trigger: leave FAILED
SIM_TRUTH = "/sim/truth"                     # evaluation only
SIM_IMAGE = "/sim/camera/image_raw"          # the simulator's camera; camera_stream relays it to IMAGE
SIM_CAMERA_INFO = "/sim/camera/camera_info"
JOINT_COMMANDS_UNGUARDED = "/lapcam/joint_commands"  # the controller's output when command_watchdog relays it
CONTROLLER_HEARTBEAT = "/lapcam/controller/heartbeat"  # std_msgs/UInt64, one per control cycle


def topic_pattern(name: str):
    """A topic filter of the recorder and the player: an exact name unless it looks like a
    regular expression (``/camera/.*``)."""
    import re

    return re.compile(name if any(c in name for c in "*[]()^$+?") else re.escape(name) + "$")
