"""One module per config section; :mod:`agv_runtime.config.schema` composes them."""
