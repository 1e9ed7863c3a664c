"""The tasks' and the settings' names, importable without the simulator: what command lines offer as choices
(`vital_jax.envs.tasks.make_task` and `vital_jax.envs.settings.SETTINGS` build what they name)."""

TASKS = ("usb", "plug", "key", "card", "pick")
SETTING_NAMES = ("in_domain", "spatial", "scene", "spatial_scene", "far")
