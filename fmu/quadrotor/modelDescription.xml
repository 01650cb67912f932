<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="2.0"
  modelName="Quadrotor"
  guid="{58305f09-f8f4-4937-8c5c-2966960e505b}"
  description="Quadrotor rigid-body plant (ENU, z up), fixed-step RK4, formation-sil"
  generationTool="formation-sil"
  version="1.0.0"
  variableNamingConvention="flat"
  numberOfEventIndicators="0">

  <CoSimulation
    modelIdentifier="Quadrotor"
    needsExecutionTool="false"
    canHandleVariableCommunicationStepSize="true"
    canInterpolateInputs="false"
    maxOutputDerivativeOrder="0"
    canRunAsynchronuously="false"
    canBeInstantiatedOnlyOncePerProcess="false"
    canNotUseMemoryManagementFunctions="false"
    canGetAndSetFMUstate="true"
    canSerializeFMUstate="true"
    providesDirectionalDerivative="false">
    <SourceFiles>
      <File name="model.c"/>
      <File name="instance.c"/>
      <File name="fmi2Functions.c"/>
    </SourceFiles>
  </CoSimulation>

  <UnitDefinitions>
    <Unit name="N"><BaseUnit kg="1" m="1" s="-2"/></Unit>
    <Unit name="N.m"><BaseUnit kg="1" m="2" s="-2"/></Unit>
    <Unit name="kg"><BaseUnit kg="1"/></Unit>
    <Unit name="kg.m2"><BaseUnit kg="1" m="2"/></Unit>
    <Unit name="m"><BaseUnit m="1"/></Unit>
    <Unit name="m/s"><BaseUnit m="1" s="-1"/></Unit>
    <Unit name="m/s2"><BaseUnit m="1" s="-2"/></Unit>
    <Unit name="rad"><BaseUnit rad="1"/></Unit>
    <Unit name="rad/s"><BaseUnit rad="1" s="-1"/></Unit>
    <Unit name="rad/s2"><BaseUnit rad="1" s="-2"/></Unit>
    <Unit name="s"><BaseUnit s="1"/></Unit>
  </UnitDefinitions>

  <LogCategories>
    <Category name="logEvents" description="Informational messages (enabled by loggingOn)"/>
    <Category name="logStatusWarning" description="Warnings"/>
    <Category name="logStatusError" description="Errors"/>
  </LogCategories>

  <DefaultExperiment startTime="0" stopTime="10" stepSize="0.01"/>

  <ModelVariables>
    <!-- index 1 -->
    <ScalarVariable name="x" valueReference="0" causality="output" variability="continuous" description="Position x (east)">
      <Real unit="m"/>
    </ScalarVariable>
    <!-- index 2 -->
    <ScalarVariable name="y" valueReference="1" causality="output" variability="continuous" description="Position y (north)">
      <Real unit="m"/>
    </ScalarVariable>
    <!-- index 3 -->
    <ScalarVariable name="z" valueReference="2" causality="output" variability="continuous" description="Position z (up)">
      <Real unit="m"/>
    </ScalarVariable>
    <!-- index 4 -->
    <ScalarVariable name="vx" valueReference="3" causality="output" variability="continuous" description="Velocity x">
      <Real unit="m/s"/>
    </ScalarVariable>
    <!-- index 5 -->
    <ScalarVariable name="vy" valueReference="4" causality="output" variability="continuous" description="Velocity y">
      <Real unit="m/s"/>
    </ScalarVariable>
    <!-- index 6 -->
    <ScalarVariable name="vz" valueReference="5" causality="output" variability="continuous" description="Velocity z">
      <Real unit="m/s"/>
    </ScalarVariable>
    <!-- index 7 -->
    <ScalarVariable name="phi" valueReference="6" causality="output" variability="continuous" description="Roll angle">
      <Real unit="rad"/>
    </ScalarVariable>
    <!-- index 8 -->
    <ScalarVariable name="theta" valueReference="7" causality="output" variability="continuous" description="Pitch angle">
      <Real unit="rad"/>
    </ScalarVariable>
    <!-- index 9 -->
    <ScalarVariable name="psi" valueReference="8" causality="output" variability="continuous" description="Yaw angle">
      <Real unit="rad"/>
    </ScalarVariable>
    <!-- index 10 -->
    <ScalarVariable name="phi_dot" valueReference="9" causality="output" variability="continuous" description="Roll rate">
      <Real unit="rad/s"/>
    </ScalarVariable>
    <!-- index 11 -->
    <ScalarVariable name="theta_dot" valueReference="10" causality="output" variability="continuous" description="Pitch rate">
      <Real unit="rad/s"/>
    </ScalarVariable>
    <!-- index 12 -->
    <ScalarVariable name="psi_dot" valueReference="11" causality="output" variability="continuous" description="Yaw rate">
      <Real unit="rad/s"/>
    </ScalarVariable>
    <!-- index 13 -->
    <ScalarVariable name="thrust" valueReference="12" causality="input" variability="continuous" description="Collective thrust U1">
      <Real unit="N" start="0"/>
    </ScalarVariable>
    <!-- index 14 -->
    <ScalarVariable name="torque_roll" valueReference="13" causality="input" variability="continuous" description="Roll input U2 (roll torque = arm_length * U2)">
      <Real unit="N" start="0"/>
    </ScalarVariable>
    <!-- index 15 -->
    <ScalarVariable name="torque_pitch" valueReference="14" causality="input" variability="continuous" description="Pitch input U3 (pitch torque = arm_length * U3)">
      <Real unit="N" start="0"/>
    </ScalarVariable>
    <!-- index 16 -->
    <ScalarVariable name="torque_yaw" valueReference="15" causality="input" variability="continuous" description="Yaw torque U4">
      <Real unit="N.m" start="0"/>
    </ScalarVariable>
    <!-- index 17 -->
    <ScalarVariable name="rotor_speed_residual" valueReference="16" causality="input" variability="continuous" description="Residual rotor speed Omega_r (gyroscopic coupling)">
      <Real unit="rad/s" start="0"/>
    </ScalarVariable>
    <!-- index 18 -->
    <ScalarVariable name="dist_roll" valueReference="17" causality="input" variability="continuous" description="Additive disturbance on roll acceleration">
      <Real unit="rad/s2" start="0"/>
    </ScalarVariable>
    <!-- index 19 -->
    <ScalarVariable name="dist_pitch" valueReference="18" causality="input" variability="continuous" description="Additive disturbance on pitch acceleration">
      <Real unit="rad/s2" start="0"/>
    </ScalarVariable>
    <!-- index 20 -->
    <ScalarVariable name="dist_yaw" valueReference="19" causality="input" variability="continuous" description="Additive disturbance on yaw acceleration">
      <Real unit="rad/s2" start="0"/>
    </ScalarVariable>
    <!-- index 21 -->
    <ScalarVariable name="dist_x" valueReference="20" causality="input" variability="continuous" description="Additive disturbance on x acceleration">
      <Real unit="m/s2" start="0"/>
    </ScalarVariable>
    <!-- index 22 -->
    <ScalarVariable name="dist_y" valueReference="21" causality="input" variability="continuous" description="Additive disturbance on y acceleration">
      <Real unit="m/s2" start="0"/>
    </ScalarVariable>
    <!-- index 23 -->
    <ScalarVariable name="dist_z" valueReference="22" causality="input" variability="continuous" description="Additive disturbance on z acceleration">
      <Real unit="m/s2" start="0"/>
    </ScalarVariable>
    <!-- index 24 -->
    <ScalarVariable name="mass" valueReference="23" causality="parameter" variability="fixed" description="Vehicle mass (> 0)">
      <Real unit="kg" start="0.65"/>
    </ScalarVariable>
    <!-- index 25 -->
    <ScalarVariable name="arm_length" valueReference="24" causality="parameter" variability="fixed" description="Arm length l (> 0)">
      <Real unit="m" start="0.23"/>
    </ScalarVariable>
    <!-- index 26 -->
    <ScalarVariable name="Ixx" valueReference="25" causality="parameter" variability="fixed" description="Moment of inertia about x (> 0)">
      <Real unit="kg.m2" start="0.0075"/>
    </ScalarVariable>
    <!-- index 27 -->
    <ScalarVariable name="Iyy" valueReference="26" causality="parameter" variability="fixed" description="Moment of inertia about y (> 0)">
      <Real unit="kg.m2" start="0.0075"/>
    </ScalarVariable>
    <!-- index 28 -->
    <ScalarVariable name="Izz" valueReference="27" causality="parameter" variability="fixed" description="Moment of inertia about z (> 0)">
      <Real unit="kg.m2" start="0.013"/>
    </ScalarVariable>
    <!-- index 29 -->
    <ScalarVariable name="Jr" valueReference="28" causality="parameter" variability="fixed" description="Rotor inertia (>= 0)">
      <Real unit="kg.m2" start="6e-05"/>
    </ScalarVariable>
    <!-- index 30 -->
    <ScalarVariable name="g" valueReference="29" causality="parameter" variability="fixed" description="Gravitational acceleration (>= 0)">
      <Real unit="m/s2" start="9.81"/>
    </ScalarVariable>
    <!-- index 31 -->
    <ScalarVariable name="x0" valueReference="30" causality="parameter" variability="fixed" description="Initial position x">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 32 -->
    <ScalarVariable name="y0" valueReference="31" causality="parameter" variability="fixed" description="Initial position y">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 33 -->
    <ScalarVariable name="z0" valueReference="32" causality="parameter" variability="fixed" description="Initial position z">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 34 -->
    <ScalarVariable name="h_internal" valueReference="33" causality="parameter" variability="fixed" description="Internal RK4 step (must be > 0 and at most the communication step)">
      <Real unit="s" start="0.001"/>
    </ScalarVariable>
  </ModelVariables>

  <ModelStructure>
    <Outputs>
      <Unknown index="1" dependencies=""/>
      <Unknown index="2" dependencies=""/>
      <Unknown index="3" dependencies=""/>
      <Unknown index="4" dependencies=""/>
      <Unknown index="5" dependencies=""/>
      <Unknown index="6" dependencies=""/>
      <Unknown index="7" dependencies=""/>
      <Unknown index="8" dependencies=""/>
      <Unknown index="9" dependencies=""/>
      <Unknown index="10" dependencies=""/>
      <Unknown index="11" dependencies=""/>
      <Unknown index="12" dependencies=""/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="1" dependencies="31"/>
      <Unknown index="2" dependencies="32"/>
      <Unknown index="3" dependencies="33"/>
      <Unknown index="4" dependencies=""/>
      <Unknown index="5" dependencies=""/>
      <Unknown index="6" dependencies=""/>
      <Unknown index="7" dependencies=""/>
      <Unknown index="8" dependencies=""/>
      <Unknown index="9" dependencies=""/>
      <Unknown index="10" dependencies=""/>
      <Unknown index="11" dependencies=""/>
      <Unknown index="12" dependencies=""/>
    </InitialUnknowns>
  </ModelStructure>

</fmiModelDescription>
