# The noiseless twin: the same bounds.
extends: waypoints.yaml
