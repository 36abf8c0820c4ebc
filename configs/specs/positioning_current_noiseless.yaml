# The noiseless twin: the same bounds.
extends: positioning_current.yaml
