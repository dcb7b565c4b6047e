# The server beside a ROS 2 Jazzy container running an rclpy probe (a haptic rig
# stand-in) that presses the ball and prints the wrenches it gets.
#   docker compose -f docker/compose.yaml up --build
# Both join the same network namespace (network_mode: service:palpate), so DDS stays
# on that private network; the server is opened beyond loopback with --lan because
# the two processes are in different containers.
services:
  palpate:
    build:
      context: ..
      dockerfile: docker/Dockerfile
    command: ["serve", "--scene", "launch_configs/scenes/box_rig.yaml", "--lan", "--duration", "60"]
    environment:
      ROS_DOMAIN_ID: "0"
  probe:
    image: ros:jazzy
    depends_on: [palpate]
    network_mode: "service:palpate"
    environment:
      ROS_DOMAIN_ID: "0"
    volumes:
      - ../tests/interop/rclpy_probe.py:/probe/rclpy_probe.py:ro
    command: ["bash", "-c", "source /opt/ros/jazzy/setup.bash && python3 /probe/rclpy_probe.py"]
