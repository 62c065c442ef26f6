from agv_runtime.cli import entry

entry()
