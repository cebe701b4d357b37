"""hw_bridge: the real G1 over Unitree DDS (rt/lowstate, rt/arm_sdk) and CAN grippers.

Not implemented yet (tracked in the hw_bridge issue). It will speak exactly the contract the sim
bridge speaks: subscribe G1_COMMAND (joint_command_t), publish G1_STATE (robot_state_t).
"""
