"""VDA 5050 2.1 over MQTT: the pure order/action machine, its message builders and the MQTT shell.

See the README section "VDA 5050 fleet interface" for what is implemented.
"""
