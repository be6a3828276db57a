<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="spring_human" guid="{c46ea1ca-adc7-403f-ac94-60a7c36f6545}"
  description="Spring human of Eq. (4): F_h = K_h (X_h - X), X_h on the desired path"
  author="wpl-mbd" version="0.1.0" generationTool="wpl-mbd (hand-written C)"
  variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="spring_human" needsExecutionTool="false"
    canHandleVariableCommunicationStepSize="true" canInterpolateInputs="false"
    maxOutputDerivativeOrder="0" canRunAsynchronuously="false"
    canBeInstantiatedOnlyOncePerProcess="false" canNotUseMemoryManagementFunctions="false"
    canGetAndSetFMUstate="false" canSerializeFMUstate="false" providesDirectionalDerivative="false">
    <SourceFiles>
      <File name="fmi2_cs.c"/>
      <File name="spring_human.c"/>
    </SourceFiles>
  </CoSimulation>
  <UnitDefinitions>
    <Unit name="m"><BaseUnit m="1"/></Unit>
    <Unit name="N"><BaseUnit kg="1" m="1" s="-2"/></Unit>
    <Unit name="N/m"><BaseUnit kg="1" s="-2"/></Unit>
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
    <!-- 4 --><ScalarVariable name="force_x_N" valueReference="3" causality="output" variability="continuous" initial="calculated"
      description="force the human applies to the robot, x">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- 5 --><ScalarVariable name="force_y_N" valueReference="4" causality="output" variability="continuous" initial="calculated"
      description="force the human applies to the robot, y">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- 6 --><ScalarVariable name="force_z_N" valueReference="5" causality="output" variability="continuous" initial="calculated"
      description="force the human applies to the robot, z">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- 7 --><ScalarVariable name="stiffness_N_per_m" valueReference="6" causality="parameter" variability="fixed" initial="exact"
      description="K_h, equivalent stiffness of the human arm (Eq. 4, Table I)">
      <Real unit="N/m" start="10.0"/>
    </ScalarVariable>
    <!-- 8 --><ScalarVariable name="path_amplitude_m" valueReference="7" causality="parameter" variability="fixed" initial="exact"
      description="amplitude of the desired path y_d(s) = offset + amplitude*sin(omega*s + phase)">
      <Real unit="m" start="0.2"/>
    </ScalarVariable>
    <!-- 9 --><ScalarVariable name="path_omega_rad_per_m" valueReference="8" causality="parameter" variability="fixed" initial="exact"
      description="spatial angular frequency omega of the desired path">
      <Real unit="rad/m" start="10.471975511965978"/>
    </ScalarVariable>
    <!-- 10 --><ScalarVariable name="path_phase_rad" valueReference="9" causality="parameter" variability="fixed" initial="exact"
      description="phase of the desired path">
      <Real unit="rad" start="4.1887902047863905"/>
    </ScalarVariable>
    <!-- 11 --><ScalarVariable name="path_offset_m" valueReference="10" causality="parameter" variability="fixed" initial="exact"
      description="offset of the desired path">
      <Real unit="m" start="0.44"/>
    </ScalarVariable>
    <!-- 12 --><ScalarVariable name="path_x_start_m" valueReference="11" causality="parameter" variability="fixed" initial="exact"
      description="start x of the desired path (P_0)">
      <Real unit="m" start="-0.7"/>
    </ScalarVariable>
    <!-- 13 --><ScalarVariable name="path_x_end_m" valueReference="12" causality="parameter" variability="fixed" initial="exact"
      description="end x of the desired path (P_N)">
      <Real unit="m" start="-0.1"/>
    </ScalarVariable>
    <!-- 14 --><ScalarVariable name="plane_z_m" valueReference="13" causality="parameter" variability="fixed" initial="exact"
      description="z of the plane of the desired path">
      <Real unit="m" start="0.0"/>
    </ScalarVariable>
    <!-- 15 --><ScalarVariable name="target_x_m" valueReference="14" causality="local" variability="continuous" initial="calculated"
      description="X_h, the desired-path point the human pulls towards, x">
      <Real unit="m"/>
    </ScalarVariable>
    <!-- 16 --><ScalarVariable name="target_y_m" valueReference="15" causality="local" variability="continuous" initial="calculated"
      description="X_h, the desired-path point the human pulls towards, y">
      <Real unit="m"/>
    </ScalarVariable>
    <!-- 17 --><ScalarVariable name="target_z_m" valueReference="16" causality="local" variability="continuous" initial="calculated"
      description="X_h, the desired-path point the human pulls towards, z">
      <Real unit="m"/>
    </ScalarVariable>
    <!-- 18 --><ScalarVariable name="target_mode" valueReference="0" causality="parameter" variability="fixed" initial="exact"
      description="0 = same_x: X_h = (c, y_d(c), plane_z), c = clamp(x, x_start, x_end); 1 = nearest point of the desired path">
      <Integer start="0"/>
    </ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="4" dependencies="1 2 3"/>
      <Unknown index="5" dependencies="1 2 3"/>
      <Unknown index="6" dependencies="1 2 3"/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="4"/>
      <Unknown index="5"/>
      <Unknown index="6"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
