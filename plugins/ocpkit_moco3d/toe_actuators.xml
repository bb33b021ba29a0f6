<?xml version="1.0" encoding="UTF-8" ?>
<!-- The weak toe actuators of Moco's example3DWalking torque-driven study (optimal force 10 N·m,
     controls within ±1): ModOpAddReserves then skips the toes, which have no active actuation in
     the muscle-driven study. -->
<OpenSimDocument Version="40000">
	<ForceSet name="toe_actuators">
		<objects>
			<CoordinateActuator name="mtp_angle_l_actuator">
				<coordinate>mtp_angle_l</coordinate>
				<optimal_force>10</optimal_force>
				<min_control>-1</min_control>
				<max_control>1</max_control>
			</CoordinateActuator>
			<CoordinateActuator name="mtp_angle_r_actuator">
				<coordinate>mtp_angle_r</coordinate>
				<optimal_force>10</optimal_force>
				<min_control>-1</min_control>
				<max_control>1</max_control>
			</CoordinateActuator>
		</objects>
	</ForceSet>
</OpenSimDocument>
