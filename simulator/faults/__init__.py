"""Faults and test harnesses: fault schedules, the fault matrix's scenarios and harness, the
system-clock restart rows, the MQTT ACL check, and a throwaway mosquitto."""
