"""Full ROS 2 installs, real flights: the controller alone, next to vrpn_mocap (motion capture) and the
bridge. The controller runs on the wall clock. Real flights use tracking mode (it holds position under
calibration error); controller_flight_75hz.yaml, the paper's law, is for reproducing the paper.

    ros2 launch quad_bringup controller.launch.py params_file:=/path/to/config/controller_tracking_75hz.yaml
"""
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument("params_file", description="params file of sosm_controller"),
        DeclareLaunchArgument("rigid_body", default_value="quad", description="vrpn_mocap tracker name"),
        Node(package="quad_sosm_control", executable="sosm_controller", name="sosm_controller", output="screen",
             parameters=[LaunchConfiguration("params_file"),
                         {"rigid_body": LaunchConfiguration("rigid_body"), "use_sim_time": False}]),
    ])
