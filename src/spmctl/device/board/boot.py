# Nothing to set up before main.py: the firmware configures its peripherals itself.
