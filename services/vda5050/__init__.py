"""The VDA 5050 gateway: MQTT master controls on one side, the forkfleet bus on the other."""
