# The pin map of the stage (Raspberry Pi Pico, RP2040), in one place. GPIO numbers.
# ESC signal wires, motors 1-4 in the bridge's order (PX4 quad-x: front-right, back-left,
# front-left, back-right). GP2/GP3 share PWM slice 1 and GP4/GP5 slice 2: one frequency for all four.
ESC = (2, 3, 4, 5)
UART_ID = 0        # UART0: the radio (XBee / SiK) at 3.3 V logic
UART_TX = 0        # GP0 -> radio DIN (RX)
UART_RX = 1        # GP1 <- radio DOUT (TX)
KILL = 15          # kill switch to ground (internal pull-up), if wired
BATTERY_ADC = 26   # GP26 = ADC0, from the battery divider
