# Configs are data: see longhot_mjx/config.py
