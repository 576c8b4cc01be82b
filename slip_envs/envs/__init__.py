"""One Gymnasium env per model, all over StrideEnv (base.py)."""
