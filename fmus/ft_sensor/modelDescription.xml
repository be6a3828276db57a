<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="ft_sensor" guid="{4c91ab65-cc51-4ab4-93c9-0fa18fc895eb}"
  description="Force sensor shaped on the Robotiq FT300: transport delay, sampling at sample_rate_Hz with zero-order hold, bias, drift, Gaussian noise, quantisation, saturation; samples use only inputs of earlier steps (no direct feedthrough; a delay shorter than the step acts as one step)"
  author="wpl-mbd" version="0.1.0" generationTool="wpl-mbd (hand-written C)"
  variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="ft_sensor" needsExecutionTool="false"
    canHandleVariableCommunicationStepSize="true" canInterpolateInputs="false"
    maxOutputDerivativeOrder="0" canRunAsynchronuously="false"
    canBeInstantiatedOnlyOncePerProcess="false" canNotUseMemoryManagementFunctions="false"
    canGetAndSetFMUstate="false" canSerializeFMUstate="false" providesDirectionalDerivative="false">
    <SourceFiles>
      <File name="fmi2_cs.c"/>
      <File name="ft_sensor.c"/>
    </SourceFiles>
  </CoSimulation>
  <UnitDefinitions>
    <Unit name="N"><BaseUnit kg="1" m="1" s="-2"/></Unit>
    <Unit name="s"><BaseUnit s="1"/></Unit>
    <Unit name="Hz"><BaseUnit s="-1"/></Unit>
    <Unit name="N/s"><BaseUnit kg="1" m="1" s="-3"/></Unit>
  </UnitDefinitions>
  <LogCategories>
    <Category name="logEvents" description="iteration changes and re-grips"/>
    <Category name="logStatusWarning"/>
    <Category name="logStatusError"/>
    <Category name="logAll"/>
  </LogCategories>
  <DefaultExperiment startTime="0.0" stepSize="0.001"/>
  <ModelVariables>
    <!-- 1 --><ScalarVariable name="force_x_N" valueReference="0" causality="input" variability="continuous"
      description="true force on the sensor, x">
      <Real unit="N" start="0.0"/>
    </ScalarVariable>
    <!-- 2 --><ScalarVariable name="force_y_N" valueReference="1" causality="input" variability="continuous"
      description="true force on the sensor, y">
      <Real unit="N" start="0.0"/>
    </ScalarVariable>
    <!-- 3 --><ScalarVariable name="force_z_N" valueReference="2" causality="input" variability="continuous"
      description="true force on the sensor, z">
      <Real unit="N" start="0.0"/>
    </ScalarVariable>
    <!-- 4 --><ScalarVariable name="measured_force_x_N" valueReference="3" causality="output" variability="continuous" initial="calculated"
      description="measured force (held sample), x">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- 5 --><ScalarVariable name="measured_force_y_N" valueReference="4" causality="output" variability="continuous" initial="calculated"
      description="measured force (held sample), y">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- 6 --><ScalarVariable name="measured_force_z_N" valueReference="5" causality="output" variability="continuous" initial="calculated"
      description="measured force (held sample), z">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- 7 --><ScalarVariable name="sample_rate_Hz" valueReference="6" causality="parameter" variability="fixed" initial="exact"
      description="sampling rate (FT300 stream mode: 100 Hz)">
      <Real unit="Hz" start="100.0"/>
    </ScalarVariable>
    <!-- 8 --><ScalarVariable name="noise_sigma_N" valueReference="7" causality="parameter" variability="fixed" initial="exact"
      description="standard deviation of the Gaussian noise per axis">
      <Real unit="N" start="0.1"/>
    </ScalarVariable>
    <!-- 9 --><ScalarVariable name="bias_x_N" valueReference="8" causality="parameter" variability="fixed" initial="exact"
      description="constant bias, x">
      <Real unit="N" start="0.0"/>
    </ScalarVariable>
    <!-- 10 --><ScalarVariable name="bias_y_N" valueReference="9" causality="parameter" variability="fixed" initial="exact"
      description="constant bias, y">
      <Real unit="N" start="0.0"/>
    </ScalarVariable>
    <!-- 11 --><ScalarVariable name="bias_z_N" valueReference="10" causality="parameter" variability="fixed" initial="exact"
      description="constant bias, z">
      <Real unit="N" start="0.0"/>
    </ScalarVariable>
    <!-- 12 --><ScalarVariable name="drift_N_per_s" valueReference="11" causality="parameter" variability="fixed" initial="exact"
      description="linear drift rate added to all three axes (drift*t_k)">
      <Real unit="N/s" start="0.0"/>
    </ScalarVariable>
    <!-- 13 --><ScalarVariable name="quantum_N" valueReference="12" causality="parameter" variability="fixed" initial="exact"
      description="resolution: value = quantum*round(value/quantum) (FT300: 0.01 N); 0 = none">
      <Real unit="N" start="0.01"/>
    </ScalarVariable>
    <!-- 14 --><ScalarVariable name="saturation_N" valueReference="13" causality="parameter" variability="fixed" initial="exact"
      description="measurement range +-saturation (FT300: 300 N)">
      <Real unit="N" start="300.0"/>
    </ScalarVariable>
    <!-- 15 --><ScalarVariable name="delay_s" valueReference="14" causality="parameter" variability="fixed" initial="exact"
      description="transport delay of the true force">
      <Real unit="s" start="0.01"/>
    </ScalarVariable>
    <!-- 16 --><ScalarVariable name="sample_time_s" valueReference="15" causality="local" variability="continuous" initial="calculated"
      description="time t_k of the held sample">
      <Real unit="s"/>
    </ScalarVariable>
    <!-- 17 --><ScalarVariable name="seed" valueReference="0" causality="parameter" variability="fixed" initial="exact"
      description="seed of the noise (Box-Muller over splitmix64)">
      <Integer start="0"/>
    </ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="4" dependencies=""/>
      <Unknown index="5" dependencies=""/>
      <Unknown index="6" dependencies=""/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="4"/>
      <Unknown index="5"/>
      <Unknown index="6"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
