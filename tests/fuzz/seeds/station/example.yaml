# A bench as `hilbench run PROFILE --station-config FILE` sees it: its ID in the records, the
# turntable, the table's limits, the magnetometers (each on a serial port of its own) and the
# receiver. Paths relative to this file.
station: lab-bench-1
turntable: modbus-tcp://192.168.10.20:502?unit=1
table_config: ../tables/example.yaml
magnetometers:
  - {port: /dev/ttyUSB0, model: hmr2300r, baud: 19200}
  - {port: /dev/ttyUSB1, model: hmr2300r}
  # Two RS-485 units on one line, told apart by their device IDs (polled in turn).
  - {bus: /dev/ttyUSB3, device_id: 1}
  - {bus: /dev/ttyUSB3, device_id: 2}
gnss: {port: /dev/ttyUSB2, model: bn250, baud: 9600}
