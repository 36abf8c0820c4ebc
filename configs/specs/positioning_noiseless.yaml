# The noiseless twin: the same bounds.
extends: positioning.yaml
