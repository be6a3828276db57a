<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="msd_human_delayed" guid="{aca0defa-ed7d-415f-adad-abce730b088c}"
  description="Mass-spring-damper human arm with voluntary motion along the desired path (progression_mode 0: minimum-jerk in time; 1: following the robot's x) and a human reaction delay: the human perceives the robot position/velocity delayed by reaction_delay_s, which moves the voluntary point in follow mode (progression_mode 1); the hand-handle contact and the re-grip use the current robot inputs (direct feedthrough pos_a, vel_a -> force_a per axis, as msd_human). In time mode (progression_mode 0) the voluntary motion does not use the robot, so the model equals msd_human"
  author="wpl-mbd" version="0.1.0" generationTool="wpl-mbd (hand-written C)"
  variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="msd_human_delayed" needsExecutionTool="false"
    canHandleVariableCommunicationStepSize="true" canInterpolateInputs="false"
    maxOutputDerivativeOrder="0" canRunAsynchronuously="false"
    canBeInstantiatedOnlyOncePerProcess="false" canNotUseMemoryManagementFunctions="false"
    canGetAndSetFMUstate="false" canSerializeFMUstate="false" providesDirectionalDerivative="false">
    <SourceFiles>
      <File name="fmi2_cs.c"/>
      <File name="msd_human_delayed.c"/>
    </SourceFiles>
  </CoSimulation>
  <UnitDefinitions>
    <Unit name="m"><BaseUnit m="1"/></Unit>
    <Unit name="m/s"><BaseUnit m="1" s="-1"/></Unit>
    <Unit name="N"><BaseUnit kg="1" m="1" s="-2"/></Unit>
    <Unit name="N/m"><BaseUnit kg="1" s="-2"/></Unit>
    <Unit name="N.s/m"><BaseUnit kg="1" s="-1"/></Unit>
    <Unit name="kg"><BaseUnit kg="1"/></Unit>
    <Unit name="s"><BaseUnit s="1"/></Unit>
    <Unit name="1"></Unit>
    <Unit name="rad"><BaseUnit rad="1"/></Unit>
    <Unit name="rad/m"><BaseUnit rad="1" m="-1"/></Unit>
  </UnitDefinitions>
  <LogCategories>
    <Category name="logEvents" description="iteration changes and re-grips"/>
    <Category name="logStatusWarning"/>
    <Category name="logStatusError"/>
    <Category name="logAll"/>
  </LogCategories>
  <DefaultExperiment startTime="0.0" stepSize="0.001"/>
  <ModelVariables>
    <!-- 1 --><ScalarVariable name="pos_x_m" valueReference="0" causality="input" variability="continuous"
      description="robot end-effector position, x (task frame)">
      <Real unit="m" start="0.0"/>
    </ScalarVariable>
    <!-- 2 --><ScalarVariable name="pos_y_m" valueReference="1" causality="input" variability="continuous"
      description="robot end-effector position, y (task frame)">
      <Real unit="m" start="0.0"/>
    </ScalarVariable>
    <!-- 3 --><ScalarVariable name="pos_z_m" valueReference="2" causality="input" variability="continuous"
      description="robot end-effector position, z (task frame)">
      <Real unit="m" start="0.0"/>
    </ScalarVariable>
    <!-- 4 --><ScalarVariable name="vel_x_m_per_s" valueReference="3" causality="input" variability="continuous"
      description="robot end-effector velocity, x">
      <Real unit="m/s" start="0.0"/>
    </ScalarVariable>
    <!-- 5 --><ScalarVariable name="vel_y_m_per_s" valueReference="4" causality="input" variability="continuous"
      description="robot end-effector velocity, y">
      <Real unit="m/s" start="0.0"/>
    </ScalarVariable>
    <!-- 6 --><ScalarVariable name="vel_z_m_per_s" valueReference="5" causality="input" variability="continuous"
      description="robot end-effector velocity, z">
      <Real unit="m/s" start="0.0"/>
    </ScalarVariable>
    <!-- 7 --><ScalarVariable name="iteration" valueReference="6" causality="input" variability="discrete"
      description="iteration number k; a new value restarts the voluntary motion (hand re-grips the handle)">
      <Real unit="1" start="0.0"/>
    </ScalarVariable>
    <!-- 8 --><ScalarVariable name="learning" valueReference="7" causality="input" variability="discrete"
      description="1 while the human guides the robot along the path; 0 (robot returning to the start): the human lets go, force 0">
      <Real unit="1" start="1.0"/>
    </ScalarVariable>
    <!-- 9 --><ScalarVariable name="force_x_N" valueReference="8" causality="output" variability="continuous" initial="calculated"
      description="force the human applies to the robot, x">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- 10 --><ScalarVariable name="force_y_N" valueReference="9" causality="output" variability="continuous" initial="calculated"
      description="force the human applies to the robot, y">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- 11 --><ScalarVariable name="force_z_N" valueReference="10" causality="output" variability="continuous" initial="calculated"
      description="force the human applies to the robot, z">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- 12 --><ScalarVariable name="hand_mass_kg" valueReference="11" causality="parameter" variability="fixed" initial="exact"
      description="m, hand (and forearm) mass">
      <Real unit="kg" start="1.5"/>
    </ScalarVariable>
    <!-- 13 --><ScalarVariable name="stiffness_N_per_m" valueReference="12" causality="parameter" variability="fixed" initial="exact"
      description="K, arm end-point stiffness pulling the hand to the voluntary point">
      <Real unit="N/m" start="200.0"/>
    </ScalarVariable>
    <!-- 14 --><ScalarVariable name="damping_N_s_per_m" valueReference="13" causality="parameter" variability="fixed" initial="exact"
      description="D, arm end-point damping">
      <Real unit="N.s/m" start="20.0"/>
    </ScalarVariable>
    <!-- 15 --><ScalarVariable name="contact_stiffness_N_per_m" valueReference="14" causality="parameter" variability="fixed" initial="exact"
      description="K_c, stiffness of the hand-handle contact">
      <Real unit="N/m" start="2000.0"/>
    </ScalarVariable>
    <!-- 16 --><ScalarVariable name="contact_damping_N_s_per_m" valueReference="15" causality="parameter" variability="fixed" initial="exact"
      description="D_c, damping of the hand-handle contact">
      <Real unit="N.s/m" start="50.0"/>
    </ScalarVariable>
    <!-- 17 --><ScalarVariable name="period_s" valueReference="16" causality="parameter" variability="fixed" initial="exact"
      description="nominal duration of one traversal (Table II: 32-57 s); progression_mode 0 only">
      <Real unit="s" start="50.0"/>
    </ScalarVariable>
    <!-- 18 --><ScalarVariable name="period_spread" valueReference="17" causality="parameter" variability="fixed" initial="exact"
      description="T_k = period_s*(1 + period_spread*u_k), u_k uniform in [-1, 1] per iteration; progression_mode 0 only">
      <Real unit="1" start="0.15"/>
    </ScalarVariable>
    <!-- 19 --><ScalarVariable name="substep_s" valueReference="18" causality="parameter" variability="fixed" initial="exact"
      description="largest internal RK4 step">
      <Real unit="s" start="0.0001"/>
    </ScalarVariable>
    <!-- 20 --><ScalarVariable name="reaction_delay_s" valueReference="19" causality="parameter" variability="fixed" initial="exact"
      description="d, human reaction delay: the voluntary point in follow mode uses the robot position/velocity at t - d (the contact force uses the current ones); no effect in time mode">
      <Real unit="s" start="0.15"/>
    </ScalarVariable>
    <!-- 21 --><ScalarVariable name="path_amplitude_m" valueReference="20" causality="parameter" variability="fixed" initial="exact"
      description="amplitude of the desired path y_d(s) = offset + amplitude*sin(omega*s + phase)">
      <Real unit="m" start="0.2"/>
    </ScalarVariable>
    <!-- 22 --><ScalarVariable name="path_omega_rad_per_m" valueReference="21" causality="parameter" variability="fixed" initial="exact"
      description="spatial angular frequency omega of the desired path">
      <Real unit="rad/m" start="10.471975511965978"/>
    </ScalarVariable>
    <!-- 23 --><ScalarVariable name="path_phase_rad" valueReference="22" causality="parameter" variability="fixed" initial="exact"
      description="phase of the desired path">
      <Real unit="rad" start="4.1887902047863905"/>
    </ScalarVariable>
    <!-- 24 --><ScalarVariable name="path_offset_m" valueReference="23" causality="parameter" variability="fixed" initial="exact"
      description="offset of the desired path">
      <Real unit="m" start="0.44"/>
    </ScalarVariable>
    <!-- 25 --><ScalarVariable name="path_x_start_m" valueReference="24" causality="parameter" variability="fixed" initial="exact"
      description="start x of the desired path (P_0)">
      <Real unit="m" start="-0.7"/>
    </ScalarVariable>
    <!-- 26 --><ScalarVariable name="path_x_end_m" valueReference="25" causality="parameter" variability="fixed" initial="exact"
      description="end x of the desired path (P_N)">
      <Real unit="m" start="-0.1"/>
    </ScalarVariable>
    <!-- 27 --><ScalarVariable name="plane_z_m" valueReference="26" causality="parameter" variability="fixed" initial="exact"
      description="z of the plane of the desired path">
      <Real unit="m" start="0.0"/>
    </ScalarVariable>
    <!-- 28 --><ScalarVariable name="voluntary_x_m" valueReference="27" causality="local" variability="continuous" initial="calculated"
      description="X_v, voluntary point on the desired path (minimum-jerk in time, or at the robot's x in follow mode), x">
      <Real unit="m"/>
    </ScalarVariable>
    <!-- 29 --><ScalarVariable name="voluntary_y_m" valueReference="28" causality="local" variability="continuous" initial="calculated"
      description="X_v, voluntary point on the desired path (minimum-jerk in time, or at the robot's x in follow mode), y">
      <Real unit="m"/>
    </ScalarVariable>
    <!-- 30 --><ScalarVariable name="voluntary_z_m" valueReference="29" causality="local" variability="continuous" initial="calculated"
      description="X_v, voluntary point on the desired path (minimum-jerk in time, or at the robot's x in follow mode), z">
      <Real unit="m"/>
    </ScalarVariable>
    <!-- 31 --><ScalarVariable name="hand_x_m" valueReference="30" causality="local" variability="continuous" initial="calculated"
      description="x_a, hand position, x">
      <Real unit="m"/>
    </ScalarVariable>
    <!-- 32 --><ScalarVariable name="hand_y_m" valueReference="31" causality="local" variability="continuous" initial="calculated"
      description="x_a, hand position, y">
      <Real unit="m"/>
    </ScalarVariable>
    <!-- 33 --><ScalarVariable name="hand_z_m" valueReference="32" causality="local" variability="continuous" initial="calculated"
      description="x_a, hand position, z">
      <Real unit="m"/>
    </ScalarVariable>
    <!-- 34 --><ScalarVariable name="iteration_period_s" valueReference="33" causality="local" variability="continuous" initial="calculated"
      description="T_k of the current iteration (0 in follow mode: no period)">
      <Real unit="s"/>
    </ScalarVariable>
    <!-- 35 --><ScalarVariable name="iteration_start_s" valueReference="34" causality="local" variability="continuous" initial="calculated"
      description="time the current voluntary motion started">
      <Real unit="s"/>
    </ScalarVariable>
    <!-- 36 --><ScalarVariable name="seed" valueReference="0" causality="parameter" variability="fixed" initial="exact"
      description="seed of the per-iteration period draw u_k (splitmix64 of seed and k); progression_mode 0 only">
      <Integer start="0"/>
    </ScalarVariable>
    <!-- 37 --><ScalarVariable name="progression_mode" valueReference="1" causality="parameter" variability="fixed" initial="exact"
      description="0 = time: X_v is a minimum-jerk traversal of the path in time (duration T_k); 1 = follow: X_v = (c, y_d(c), plane_z), c = clamp(robot x, x_start, x_end), V_v = (V_x, y_d'(c) V_x, 0) inside, 0 where clamped (robot pos/vel as perceived, delayed by reaction_delay_s)">
      <Integer start="0"/>
    </ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <!-- direct feedthrough per axis in both progression modes: the contact force uses the current robot
         pos/vel; the delayed (perceived) robot state moves X_v, which acts on the hand state only -->
    <Outputs>
      <Unknown index="9" dependencies="1 4"/>
      <Unknown index="10" dependencies="2 5"/>
      <Unknown index="11" dependencies="3 6"/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="9"/>
      <Unknown index="10"/>
      <Unknown index="11"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
