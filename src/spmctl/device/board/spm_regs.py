# Register map of the parts the firmware drives, each value cited.
#
# [PS] nRF52840 Product Specification v1.7 (Nordic Semiconductor, 2021):
#      4.2.4 "Instantiation" (peripheral base addresses), 6.9 GPIO (6.9.2 registers),
#      6.17 PWM (6.17.5 registers).
# [DS] LSM6DSO datasheet DS12140 rev 2 (STMicroelectronics, 2019): table 2 (sensitivities),
#      section 8 (register map), section 9 (register description).
# [AN] AN5192 rev 2 (STMicroelectronics): LSM6DSO FIFO, section 9.
# MicroPython: const() folds these into the bytecode; nothing here runs at import except the
# constant definitions.
from micropython import const

# ---------------------------------------------------------------- nRF52840 PWM [PS 6.17]
PWM0 = const(0x4001C000)  # [PS 4.2.4] PWM0 base: motor 0
PWM1 = const(0x40021000)  # [PS 4.2.4] PWM1 base: motor 1
PWM2 = const(0x40022000)  # [PS 4.2.4] PWM2 base: motor 2
PWM_TASKS_STOP = const(0x004)       # write 1: stop generation at the end of the current period
PWM_TASKS_SEQSTART0 = const(0x008)  # write 1: load SEQ[0]'s first value and start playing it
PWM_EVENTS_STOPPED = const(0x104)   # 1 once the PWM has stopped
PWM_EVENTS_SEQEND0 = const(0x110)   # 1 once SEQ[0]'s last value was applied to the counter
PWM_SHORTS = const(0x200)           # shortcuts; 0 = none (the idle tail holds the pin)
PWM_ENABLE = const(0x500)           # 1 = PWM enabled
PWM_MODE = const(0x504)             # 0 = Up counter (edge-aligned)
PWM_COUNTERTOP = const(0x508)       # period in PWM clock ticks, 3 ... 32767
PWM_PRESCALER = const(0x50C)        # PWM clock = 16 MHz / 2**PRESCALER, 0 ... 7
PWM_DECODER = const(0x510)          # bits 1:0 LOAD (0 Common), bit 8 MODE (0 RefreshCount)
PWM_LOOP = const(0x514)             # 0 = play the sequence once
PWM_SEQ0_PTR = const(0x520)         # RAM address of SEQ[0] (EasyDMA reads 16-bit values)
PWM_SEQ0_CNT = const(0x524)         # number of 16-bit values in SEQ[0]
PWM_SEQ0_REFRESH = const(0x528)     # extra periods per value (0: one period per value)
PWM_SEQ0_ENDDELAY = const(0x52C)    # periods added after SEQ[0] (0)
PWM_PSEL_OUT0 = const(0x560)        # channel 0 pin: bits 4:0 PIN, bit 5 PORT, bit 31 1=off
PWM_PSEL_OUT1 = const(0x564)
PWM_PSEL_OUT2 = const(0x568)
PWM_PSEL_OUT3 = const(0x56C)
PSEL_DISCONNECTED = const(0x80000000)  # [PS 6.17.5] PSEL.OUT CONNECT bit 31 = 1
PWM_CLOCK_HZ = const(16000000)     # [PS 6.17] PWM_CLK before the prescaler
PWM_TOP_MAX = const(32767)         # [PS 6.17.5] COUNTERTOP is 15 bits
SEQ_FALLING = const(0x8000)        # [PS 6.17] value bit 15 POLARITY=1: high from period start
#                                    until COMPARE (bits 14:0), then low; COMPARE 0: stays low

# ---------------------------------------------------------------- nRF52840 GPIO [PS 6.9]
P0 = const(0x50000000)  # [PS 4.2.4] GPIO port 0 base
P1 = const(0x50000300)  # [PS 4.2.4] GPIO port 1 base
GPIO_OUTSET = const(0x508)  # write 1s: drive those pins high
GPIO_OUTCLR = const(0x50C)  # write 1s: drive those pins low
GPIO_DIRSET = const(0x518)  # write 1s: make those pins outputs

# ---------------------------------------------------------------- LSM6DSO [DS 8, 9]
IMU_ADDR = const(0x6A)       # [DS 6.3] 7-bit I2C address with SA0 = 0
WHO_AM_I = const(0x0F)       # [DS 9.13] reads 0x6C
WHO_AM_I_VALUE = const(0x6C)
FIFO_CTRL3 = const(0x09)     # [DS 9.3] BDR_GY bits 7:4, BDR_XL bits 3:0 (batch rates)
FIFO_CTRL4 = const(0x0A)     # [DS 9.4] FIFO_MODE bits 2:0 (110 continuous)
CTRL1_XL = const(0x10)       # [DS 9.15] ODR_XL bits 7:4, FS_XL bits 3:2
CTRL2_G = const(0x11)        # [DS 9.16] ODR_G bits 7:4, FS_G bits 3:2
CTRL3_C = const(0x12)        # [DS 9.17] BDU bit 6, IF_INC bit 2, SW_RESET bit 0
FIFO_STATUS1 = const(0x3A)   # [DS 9.42] DIFF_FIFO bits 7:0 (unread words)
FIFO_STATUS2 = const(0x3B)   # [DS 9.43] bit 6 FIFO_OVR_IA, bits 1:0 DIFF_FIFO bits 9:8
FIFO_DATA_OUT_TAG = const(0x78)  # [DS 9.83] TAG_SENSOR bits 7:3, TAG_CNT 2:1, parity 0
#   then X_L ... Z_H (0x79-0x7E); [AN 9] with IF_INC the address wraps 0x7E -> 0x78, so one
#   burst of 7*n bytes reads n words
CTRL3_RESET = const(0x01)
CTRL3_RUN = const(0x44)      # BDU | IF_INC
ODR_208 = const(0x5)         # [DS 9.15/9.16] 0101: 208 Hz (also the FIFO batch rate code)
FS_XL_4G = const(0x2)        # [DS 9.15] FS_XL 10: +-4 g
FS_G_500 = const(0x1)        # [DS 9.16] FS_G 01: +-500 dps
FIFO_CONTINUOUS = const(0x6)  # [DS 9.4] FIFO_MODE 110
TAG_GYRO = const(0x01)       # [DS 9.83 table] gyroscope NC
TAG_ACCEL = const(0x02)      # [DS 9.83 table] accelerometer NC
IMU_ODR_HZ = const(208)
ACCEL_UG_PER_LSB = const(122)  # [DS table 2] 0.122 mg/LSB at +-4 g (in micro-g)
GYRO_UDPS_PER_LSB = const(17500)  # [DS table 2] 17.50 mdps/LSB at +-500 dps (micro-dps)
