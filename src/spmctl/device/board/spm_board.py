# The wiring of our board: Arduino Nano 33 BLE pins (nRF52840 port.pin) and drive constants.
# Change here for another build; the host learns all of it from `identify`.
from micropython import const

STEP_PINS = ((1, 11), (1, 12), (1, 15))  # D2, D3, D4: STEP of drivers 0, 1, 2 (PWM0..2 ch 0)
DIR_PINS = ((0, 23), (0, 21), (0, 27))   # D7, D8, D9: DIR of drivers 0, 1, 2
ENABLE_PIN = (1, 2)                      # D10: ENABLE of all drivers, active low
I2C_SCL = 'P0.02'                        # A5 / SCL
I2C_SDA = 'P0.31'                        # A4 / SDA
I2C_HZ = const(400000)

STEPS_PER_REV = const(200)
MICROSTEPS = const(4)
PULLEY_RATIO = '5.2'      # motor turns per actuator turn (text: no float in the firmware)
MAX_STEP_RATE = const(5000)  # microsteps per second
SLOT_US = const(20000)
MAX_STEPS_PER_SLOT = const(100)  # MAX_STEP_RATE * SLOT_US / 1e6
QUEUE_SLOTS = const(16)          # slots the firmware can hold ahead
KEEP_REPORTS = const(16)         # reports kept for RESEND (320 ms; a power of two)
SILENCE_SLOTS = const(10)        # host silence (no valid frame) that stops the motors
PULSE_US = const(2)              # STEP high time (drivers need >= 1 us)
