<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="SingleTrack" guid="{5d0f3c1e-7b2a-4c8e-9a61-3f2b8e4d1c70}"
  description="Nonlinear single-track (bicycle) vehicle with Fiala brush tires, static axle loads, optional first-order rate-limited steering actuator and per-axle tire-parameter scales; ISO 8855 axes, SI units; fixed-step RK4 (h_int) inside each communication step. Plant of the GCMPC steer-by-wire driver assistance (Massera, Terra, Wolf)."
  generationTool="gcmpc-fmu fmu_build" author="gcmpc-fmu" version="0.1.0" license="BSD-3-Clause"
  variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="SingleTrack" canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUstate="true" canSerializeFMUstate="true" canNotUseMemoryManagementFunctions="true"
    canInterpolateInputs="false" maxOutputDerivativeOrder="0" canRunAsynchronuously="false"
    canBeInstantiatedOnlyOncePerProcess="false" providesDirectionalDerivative="false">
    <SourceFiles>
      <File name="fmi2Functions.c"/>
      <File name="cosimulation.c"/>
      <File name="model.c"/>
    </SourceFiles>
  </CoSimulation>
  <UnitDefinitions>
    <Unit name="rad"><BaseUnit rad="1"/></Unit>
    <Unit name="m/s2"><BaseUnit m="1" s="-2"/></Unit>
    <Unit name="1"><BaseUnit/></Unit>
    <Unit name="m"><BaseUnit m="1"/></Unit>
    <Unit name="m/s"><BaseUnit m="1" s="-1"/></Unit>
    <Unit name="rad/s"><BaseUnit rad="1" s="-1"/></Unit>
    <Unit name="N"><BaseUnit kg="1" m="1" s="-2"/></Unit>
    <Unit name="kg"><BaseUnit kg="1"/></Unit>
    <Unit name="kg.m2"><BaseUnit kg="1" m="2"/></Unit>
    <Unit name="N/rad"><BaseUnit kg="1" m="1" s="-2" rad="-1"/></Unit>
    <Unit name="s"><BaseUnit s="1"/></Unit>
  </UnitDefinitions>
  <LogCategories>
    <Category name="logStatusError" description="errors, e.g. an invalid parameter (always logged)"/>
    <Category name="logStatusWarning" description="warnings"/>
  </LogCategories>
  <DefaultExperiment startTime="0" stopTime="10" stepSize="0.02"/>
  <ModelVariables>
    <!-- index 1 -->
    <ScalarVariable name="delta_cmd" valueReference="1" description="road-wheel angle command, positive left (acts directly when the actuator is off)" causality="input" variability="continuous">
      <Real unit="rad" start="0"/>
    </ScalarVariable>
    <!-- index 2 -->
    <ScalarVariable name="ax_cmd" valueReference="2" description="longitudinal traction demand per unit mass" causality="input" variability="continuous">
      <Real unit="m/s2" start="0"/>
    </ScalarVariable>
    <!-- index 3 -->
    <ScalarVariable name="Cf_scale" valueReference="3" description="front cornering-stiffness multiplier (&gt; 0)" causality="input" variability="continuous">
      <Real unit="1" start="1"/>
    </ScalarVariable>
    <!-- index 4 -->
    <ScalarVariable name="Cr_scale" valueReference="4" description="rear cornering-stiffness multiplier (&gt; 0)" causality="input" variability="continuous">
      <Real unit="1" start="1"/>
    </ScalarVariable>
    <!-- index 5 -->
    <ScalarVariable name="mu_f_scale" valueReference="5" description="front friction-coefficient multiplier (&gt; 0)" causality="input" variability="continuous">
      <Real unit="1" start="1"/>
    </ScalarVariable>
    <!-- index 6 -->
    <ScalarVariable name="mu_r_scale" valueReference="6" description="rear friction-coefficient multiplier (&gt; 0)" causality="input" variability="continuous">
      <Real unit="1" start="1"/>
    </ScalarVariable>
    <!-- index 7 -->
    <ScalarVariable name="Rmu_f_scale" valueReference="7" description="front friction-ratio multiplier (&gt; 0)" causality="input" variability="continuous">
      <Real unit="1" start="1"/>
    </ScalarVariable>
    <!-- index 8 -->
    <ScalarVariable name="Rmu_r_scale" valueReference="8" description="rear friction-ratio multiplier (&gt; 0)" causality="input" variability="continuous">
      <Real unit="1" start="1"/>
    </ScalarVariable>
    <!-- index 9 -->
    <ScalarVariable name="X" valueReference="10" description="global position x of the CG" causality="output" variability="continuous" initial="calculated">
      <Real unit="m"/>
    </ScalarVariable>
    <!-- index 10 -->
    <ScalarVariable name="Y" valueReference="11" description="global position y of the CG" causality="output" variability="continuous" initial="calculated">
      <Real unit="m"/>
    </ScalarVariable>
    <!-- index 11 -->
    <ScalarVariable name="psi" valueReference="12" description="heading (yaw angle) from global X, positive left" causality="output" variability="continuous" initial="calculated">
      <Real unit="rad"/>
    </ScalarVariable>
    <!-- index 12 -->
    <ScalarVariable name="vx" valueReference="13" description="longitudinal velocity (body x)" causality="output" variability="continuous" initial="calculated">
      <Real unit="m/s"/>
    </ScalarVariable>
    <!-- index 13 -->
    <ScalarVariable name="vy" valueReference="14" description="lateral velocity (body y, positive left)" causality="output" variability="continuous" initial="calculated">
      <Real unit="m/s"/>
    </ScalarVariable>
    <!-- index 14 -->
    <ScalarVariable name="r" valueReference="15" description="yaw rate, positive left" causality="output" variability="continuous" initial="calculated">
      <Real unit="rad/s"/>
    </ScalarVariable>
    <!-- index 15 -->
    <ScalarVariable name="ay" valueReference="16" description="lateral acceleration (body y) = (Fyf cos(delta) + Fyr)/m" causality="output" variability="continuous" initial="calculated">
      <Real unit="m/s2"/>
    </ScalarVariable>
    <!-- index 16 -->
    <ScalarVariable name="beta" valueReference="17" description="sideslip angle at the CG atan2(vy, max(vx, vx_min))" causality="output" variability="continuous" initial="calculated">
      <Real unit="rad"/>
    </ScalarVariable>
    <!-- index 17 -->
    <ScalarVariable name="alpha_f" valueReference="18" description="front slip angle" causality="output" variability="continuous" initial="calculated">
      <Real unit="rad"/>
    </ScalarVariable>
    <!-- index 18 -->
    <ScalarVariable name="alpha_r" valueReference="19" description="rear slip angle" causality="output" variability="continuous" initial="calculated">
      <Real unit="rad"/>
    </ScalarVariable>
    <!-- index 19 -->
    <ScalarVariable name="Fyf" valueReference="20" description="front axle lateral force (tire axes)" causality="output" variability="continuous" initial="calculated">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- index 20 -->
    <ScalarVariable name="Fyr" valueReference="21" description="rear axle lateral force (tire axes)" causality="output" variability="continuous" initial="calculated">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- index 21 -->
    <ScalarVariable name="delta" valueReference="22" description="actual road-wheel angle" causality="output" variability="continuous" initial="calculated">
      <Real unit="rad"/>
    </ScalarVariable>
    <!-- index 22 -->
    <ScalarVariable name="Fzf" valueReference="23" description="static front normal load m g b/L" causality="output" variability="continuous" initial="calculated">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- index 23 -->
    <ScalarVariable name="Fzr" valueReference="24" description="static rear normal load m g a/L" causality="output" variability="continuous" initial="calculated">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- index 24 -->
    <ScalarVariable name="m" valueReference="30" description="vehicle mass (&gt; 0)" causality="parameter" variability="tunable" initial="exact">
      <Real unit="kg" start="1231"/>
    </ScalarVariable>
    <!-- index 25 -->
    <ScalarVariable name="Iz" valueReference="31" description="yaw moment of inertia (&gt; 0)" causality="parameter" variability="tunable" initial="exact">
      <Real unit="kg.m2" start="2034.5"/>
    </ScalarVariable>
    <!-- index 26 -->
    <ScalarVariable name="a" valueReference="32" description="CG to front axle (&gt; 0)" causality="parameter" variability="tunable" initial="exact">
      <Real unit="m" start="1.07"/>
    </ScalarVariable>
    <!-- index 27 -->
    <ScalarVariable name="b" valueReference="33" description="CG to rear axle (&gt; 0)" causality="parameter" variability="tunable" initial="exact">
      <Real unit="m" start="1.4"/>
    </ScalarVariable>
    <!-- index 28 -->
    <ScalarVariable name="Cf" valueReference="34" description="front axle cornering stiffness (&gt; 0)" causality="parameter" variability="tunable" initial="exact">
      <Real unit="N/rad" start="100000"/>
    </ScalarVariable>
    <!-- index 29 -->
    <ScalarVariable name="Cr" valueReference="35" description="rear axle cornering stiffness (&gt; 0)" causality="parameter" variability="tunable" initial="exact">
      <Real unit="N/rad" start="130000"/>
    </ScalarVariable>
    <!-- index 30 -->
    <ScalarVariable name="mu" valueReference="36" description="tire-road friction coefficient (&gt; 0)" causality="parameter" variability="tunable" initial="exact">
      <Real unit="1" start="1"/>
    </ScalarVariable>
    <!-- index 31 -->
    <ScalarVariable name="Rmu_f" valueReference="37" description="front dynamic/static friction ratio, in (0, 1]" causality="parameter" variability="tunable" initial="exact">
      <Real unit="1" start="0.8"/>
    </ScalarVariable>
    <!-- index 32 -->
    <ScalarVariable name="Rmu_r" valueReference="38" description="rear dynamic/static friction ratio, in (0, 1]" causality="parameter" variability="tunable" initial="exact">
      <Real unit="1" start="0.8"/>
    </ScalarVariable>
    <!-- index 33 -->
    <ScalarVariable name="g" valueReference="39" description="gravitational acceleration (&gt; 0)" causality="parameter" variability="tunable" initial="exact">
      <Real unit="m/s2" start="9.81"/>
    </ScalarVariable>
    <!-- index 34 -->
    <ScalarVariable name="h_int" valueReference="40" description="internal fixed RK4 step, in [1e-7, 0.1] s" causality="parameter" variability="tunable" initial="exact">
      <Real unit="s" start="0.001"/>
    </ScalarVariable>
    <!-- index 35 -->
    <ScalarVariable name="vx_min" valueReference="41" description="low-speed regularization: slip angles use max(vx, vx_min) (&gt; 0)" causality="parameter" variability="tunable" initial="exact">
      <Real unit="m/s" start="1"/>
    </ScalarVariable>
    <!-- index 36 -->
    <ScalarVariable name="actuator_enabled" valueReference="42" description="steering actuator on: delta follows delta_cmd through a first-order lag with a rate limit" causality="parameter" variability="fixed" initial="exact">
      <Boolean start="false"/>
    </ScalarVariable>
    <!-- index 37 -->
    <ScalarVariable name="actuator_tau" valueReference="43" description="actuator time constant (&gt; 0)" causality="parameter" variability="tunable" initial="exact">
      <Real unit="s" start="0.05"/>
    </ScalarVariable>
    <!-- index 38 -->
    <ScalarVariable name="actuator_rate_max" valueReference="44" description="actuator road-wheel rate limit (&gt; 0)" causality="parameter" variability="tunable" initial="exact">
      <Real unit="rad/s" start="1"/>
    </ScalarVariable>
    <!-- index 39 -->
    <ScalarVariable name="X0" valueReference="50" description="initial X" causality="parameter" variability="fixed" initial="exact">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 40 -->
    <ScalarVariable name="Y0" valueReference="51" description="initial Y" causality="parameter" variability="fixed" initial="exact">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 41 -->
    <ScalarVariable name="psi0" valueReference="52" description="initial heading" causality="parameter" variability="fixed" initial="exact">
      <Real unit="rad" start="0"/>
    </ScalarVariable>
    <!-- index 42 -->
    <ScalarVariable name="vx0" valueReference="53" description="initial longitudinal velocity (&gt;= 0)" causality="parameter" variability="fixed" initial="exact">
      <Real unit="m/s" start="10"/>
    </ScalarVariable>
    <!-- index 43 -->
    <ScalarVariable name="vy0" valueReference="54" description="initial lateral velocity" causality="parameter" variability="fixed" initial="exact">
      <Real unit="m/s" start="0"/>
    </ScalarVariable>
    <!-- index 44 -->
    <ScalarVariable name="r0" valueReference="55" description="initial yaw rate" causality="parameter" variability="fixed" initial="exact">
      <Real unit="rad/s" start="0"/>
    </ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="9"/>
      <Unknown index="10"/>
      <Unknown index="11"/>
      <Unknown index="12"/>
      <Unknown index="13"/>
      <Unknown index="14"/>
      <Unknown index="15"/>
      <Unknown index="16"/>
      <Unknown index="17"/>
      <Unknown index="18"/>
      <Unknown index="19"/>
      <Unknown index="20"/>
      <Unknown index="21"/>
      <Unknown index="22"/>
      <Unknown index="23"/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="9"/>
      <Unknown index="10"/>
      <Unknown index="11"/>
      <Unknown index="12"/>
      <Unknown index="13"/>
      <Unknown index="14"/>
      <Unknown index="15"/>
      <Unknown index="16"/>
      <Unknown index="17"/>
      <Unknown index="18"/>
      <Unknown index="19"/>
      <Unknown index="20"/>
      <Unknown index="21"/>
      <Unknown index="22"/>
      <Unknown index="23"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
