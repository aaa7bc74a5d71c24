"""Full ROS 2 installs: the simulator and the controller, with the same params files `quadfly fly` uses.

    export ROS_DOMAIN_ID=42 ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST   # the sim refuses anything else
    ros2 launch quad_bringup sim_flight.launch.py config_dir:=/path/to/quad_sosm/config

The controller flies tracking mode, as on a real vehicle (controller_flight_75hz.yaml: the paper's law).
Then fly with the services (`ros2 service call /arm std_srvs/srv/Trigger`, `/takeoff`, `/land`, ...)
or `quadfly fly`'s mission. In lockstep the controller runs on the simulator's /clock.
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node


def generate_launch_description():
    cfg = LaunchConfiguration("config_dir")
    return LaunchDescription([
        DeclareLaunchArgument("config_dir", description="the repository's config/ directory"),
        DeclareLaunchArgument("use_sim_time", default_value="true",
                              description="true with the sim in lockstep (it publishes /clock)"),
        Node(package="quad_sim_node", executable="quad_sim", name="quad_sim", output="screen",
             parameters=[PathJoinSubstitution([cfg, "paper_vehicle.yaml"]),
                         PathJoinSubstitution([cfg, "sim_flight.yaml"])]),
        Node(package="quad_sosm_control", executable="sosm_controller", name="sosm_controller", output="screen",
             parameters=[PathJoinSubstitution([cfg, "controller_tracking_75hz.yaml"]),
                         PathJoinSubstitution([cfg, "controller_sim.yaml"]),      # no bridge: no vehicle link
                         {"use_sim_time": LaunchConfiguration("use_sim_time")}]),
    ])
