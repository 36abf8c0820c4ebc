# The noiseless twin: the same bounds.
extends: waypoints_fast.yaml
