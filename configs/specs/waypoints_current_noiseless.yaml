# The noiseless twin: the same bounds.
extends: waypoints_current.yaml
