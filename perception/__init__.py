"""perception: camera image -> task label by sequential yes/no questions to a VLM.

Not implemented yet (tracked in the perception issue): the question tree, the Molmo-7B-O 4-bit and
generic local-VLM backends, the scene-oracle backend for sim/CI, and the process that subscribes
HEAD_CAMERA_RGB and publishes TASK_LABEL (task_label_t). Nothing in the stack depends on it yet.
"""
